"""VectorNet: the polyline subgraph and the global graph (FTGN_SPEC §2.1, §2.2).

The subgraph keeps the official 19-slot virtual padding: every polyline is padded to V = 19
slots, and the padded slots (zero input) go through the layers and into the output max. All padded
slots of a polyline carry the same feature at every layer, so a polyline with n < W vectors gives
the same result on its first W slots as on all 19 (at least one padded slot is kept). The subgraph
uses this to run short polylines (lanes: 9 vectors) on ``SHORT_WIDTH`` slots: identical math,
about half the work.
"""

from __future__ import annotations

from typing import Any, cast

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from ftgn.modeling.model.layers import DualAttn, MLPBlock
from ftgn.pipeline.vectors import LANE_ATTRIBUTE_COLUMNS, VECTOR_COLUMNS, VECTOR_WIDTH

SHORT_WIDTH = 10
"""Slots used for polylines with fewer than this many vectors (9 vectors + 1 virtual slot)."""


class _NeighbourMax(torch.autograd.Function):
    """n_j = max(0, max over valid slots k != j of e_k), with a gather/scatter backward.

    e: (P, W, D) >= 0 (post-ReLU), valid: (P, W, 1) float 0/1 -> (P, W, D). With the top value
    m1 at slot i1 and the runner-up m2 at slot i2 (per channel), n_j = m2 at j = i1, else m1.
    """

    @staticmethod
    def forward(ctx: Any, e: Tensor, valid: Tensor) -> Tensor:
        masked = e * valid
        m1, i1 = masked.max(dim=1, keepdim=True)
        m2, i2 = masked.scatter_(1, i1, -1.0).max(dim=1, keepdim=True)
        m2 = m2.clamp_(min=0.0)
        ctx.save_for_backward(i1, i2, valid)
        slot = torch.arange(e.shape[1], device=e.device).view(1, -1, 1)
        return torch.where(slot == i1, m2, m1)

    @staticmethod
    def backward(ctx: Any, grad: Tensor) -> tuple[Tensor, None]:
        i1, i2, valid = ctx.saved_tensors
        at_top = grad.gather(1, i1)
        grad_e = torch.zeros_like(grad).scatter_add_(1, i1, grad.sum(1, keepdim=True) - at_top)
        return grad_e.scatter_add_(1, i2, at_top).mul_(valid), None


class SubGraph(nn.Module):
    """3 x [MLPBlock(-> H/2) per slot, concat with the neighbours' max] then max over slots."""

    columns: Tensor
    """(C,) int64 columns of the 128-wide vector row that the compact layout keeps (a buffer)."""

    def __init__(self, hidden: int, *, layers: int = 3, lane_attributes: bool = False) -> None:
        super().__init__()
        half = hidden // 2
        self.layers = nn.ModuleList(
            [MLPBlock(VECTOR_WIDTH, half)] + [MLPBlock(hidden, half) for _ in range(layers - 1)]
        )
        columns = VECTOR_COLUMNS + (LANE_ATTRIBUTE_COLUMNS if lane_attributes else ())
        self.register_buffer("columns", torch.tensor(columns), persistent=False)

    def _encode(self, vectors: Tensor, valid: Tensor) -> Tensor:
        """vectors: (P, W, C) compact, valid: (P, W) bool -> (P, H)."""
        valid = valid.unsqueeze(-1).to(vectors.dtype)
        first = cast(MLPBlock, self.layers[0])
        # The 128-wide input is zero outside VECTOR_COLUMNS: multiply by those weight columns only.
        x = F.linear(vectors, first.linear.weight[:, self.columns], first.linear.bias)
        e = torch.relu_(first.norm(x))
        for layer in self.layers[1:]:
            neighbours = _NeighbourMax.apply(e, valid)  # type: ignore[no-untyped-call]  # torch's Function.apply is untyped
            e = layer(torch.cat([e, neighbours], dim=-1))
        # Last layer: max over slots of [e_j, n_j] = [max_j e_j (padded slots included), m1], since
        # n_j = m1 at every slot but one and m2 <= m1.
        return torch.cat([e.amax(dim=1), (e * valid).amax(dim=1)], dim=-1)

    def forward(self, vectors: Tensor, valid: Tensor) -> Tensor:
        """vectors: (P, V, C) compact features, valid: (P, V) bool with the valid slots first
        -> (P, H) polyline features."""
        short = valid.sum(dim=1) < SHORT_WIDTH
        if vectors.shape[1] <= SHORT_WIDTH or not bool(short.any()):
            return self._encode(vectors, valid)
        if bool(short.all()):
            return self._encode(vectors[:, :SHORT_WIDTH], valid[:, :SHORT_WIDTH])
        idx_short = short.nonzero().squeeze(1)
        idx_long = (~short).nonzero().squeeze(1)
        f_short = self._encode(vectors[idx_short, :SHORT_WIDTH], valid[idx_short, :SHORT_WIDTH])
        f_long = self._encode(vectors[idx_long], valid[idx_long])
        out = f_short.new_zeros(vectors.shape[0], f_short.shape[1])
        return out.index_copy_(0, idx_short, f_short).index_copy_(0, idx_long, f_long)


class VectorNet(nn.Module):
    """Subgraph per polyline, then L2-normalized node features and one DualAttn over valid nodes."""

    def __init__(
        self, hidden: int, *, key_bias: bool = True, lane_attributes: bool = False
    ) -> None:
        super().__init__()
        self.subgraph = SubGraph(hidden, lane_attributes=lane_attributes)
        self.global_graph = DualAttn(hidden, key_bias=key_bias)

    def forward(
        self, vectors: Tensor, valid: Tensor, slot: Tensor, num_slots: int, key_mask: Tensor
    ) -> Tensor:
        """vectors: (P, V, C), valid: (P, V), slot: (P,) flat index b * N + n of each polyline,
        num_slots: B * N, key_mask: bool (B, 1, 1, N) -> X^VN (B, N, H)."""
        feats = self.subgraph(vectors, valid)
        nodes = feats.new_zeros(num_slots, feats.shape[1]).index_copy_(0, slot, feats)
        nodes = F.normalize(nodes.view(key_mask.shape[0], -1, feats.shape[1]), dim=-1)
        x_vn: Tensor = self.global_graph(nodes, key_mask)
        return x_vn
