"""The scene-memory encoder Phi_mem (FTGN_SPEC §2.3), canonical padding (§2.13).

``Y = g0(X)``; three times ``Y <- LN(Y + ReLU(SelfAttn_2heads(Y)))`` with every row attending over
the scene's valid nodes; then a max over the valid rows. The same weights serve m_0 = Phi_mem(X^VN)
and every temporal step.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn
from torch.utils.checkpoint import checkpoint

from ftgn.modeling.model.layers import MLPBlock, SelfAttn


class MemoryLayer(nn.Module):
    """``Y <- LN(Y + ReLU(SelfAttn(H, head_dim H/2, 2 heads)(Y)))``."""

    def __init__(self, hidden: int, *, key_bias: bool = True) -> None:
        super().__init__()
        self.attn = SelfAttn(hidden, hidden // 2, 2, key_bias=key_bias)
        self.norm = nn.LayerNorm(hidden)

    def forward(self, y: Tensor, key_mask: Tensor) -> Tensor:
        out: Tensor = self.norm(y + F.relu(self.attn(y, key_mask)))
        return out


class SceneMemoryEncoder(nn.Module):
    """Phi_mem: (B, N, H) node features -> (B, H) scene summary."""

    def __init__(self, hidden: int, *, layers: int = 3, key_bias: bool = True) -> None:
        super().__init__()
        self.g0 = MLPBlock(hidden, hidden)
        self.layers = nn.ModuleList([MemoryLayer(hidden, key_bias=key_bias) for _ in range(layers)])
        self.recompute = False
        """Recompute this encoder in backward instead of holding its activations (see
        :meth:`FTGN.recompute_memory`); the gradients are the same bits."""

    def forward(self, x: Tensor, key_mask: Tensor, node_mask: Tensor) -> Tensor:
        """x: (B, N, H), key_mask: bool (B, 1, 1, N), node_mask: bool (B, N) -> (B, H)."""
        if self.recompute and torch.is_grad_enabled():
            out: Tensor = checkpoint(self._encode, x, key_mask, node_mask, use_reentrant=False)
            return out
        return self._encode(x, key_mask, node_mask)

    def _encode(self, x: Tensor, key_mask: Tensor, node_mask: Tensor) -> Tensor:
        y = self.g0(x)
        for layer in self.layers:
            y = layer(y, key_mask)
        pooled: Tensor = y.masked_fill_(~node_mask.unsqueeze(-1), float("-inf")).amax(dim=1)
        return pooled
