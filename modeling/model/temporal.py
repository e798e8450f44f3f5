"""The temporal-graph loop with the sequential and scene memories (FTGN_SPEC §2.4).

For each step s (frames s*S .. s*S+S-1 merged):
1. ``X <- X + g1((X + phi(t_s)) * agent_mask)``  (if fuse_time; lanes and padding get g1(0));
2. ``X <- DualAttn_TG(X, A_s)``, rows without an edge attend over the scene's valid nodes;
3. ``h_seq <- GRU_seq(X[:, 0], h_seq)``  (if seq_memory, h_seq starts at 0);
4. ``m <- GRU_scene(Phi_mem(X), m)``  (if scene_memory, m starts at m_0 = Phi_mem(X^VN)).

The node features never depend on the memories, so the loop runs steps 1-2 first and then the
memories over all steps at once: Phi_mem sees X^VN and the S step features as one batch of
(S + 1) * B scenes (same math, far fewer and larger kernels), and the GRUs scan their inputs.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor, nn

from ftgn.modeling.model.config import ModelConfig
from ftgn.modeling.model.layers import DualAttn, ResCatDecoder, TimeEncode
from ftgn.modeling.model.memory import SceneMemoryEncoder


@dataclass(frozen=True)
class NodeIndex:
    """Where the valid nodes of a padded (B, N) batch are; shared by the model's modules."""

    node_mask: Tensor
    """(B, N) bool: valid nodes."""
    key_mask: Tensor
    """(B, 1, 1, N) bool: node_mask as an attention key mask."""
    agent_rows: Tensor
    """(R,) int64 flat index b * N + n of every agent node."""
    agent_scene: Tensor
    """(R,) int64 scene b of every agent node."""


@dataclass(frozen=True)
class TemporalState:
    x: Tensor
    """(B, N, H) X_T: node features after the last step."""
    h_seq: Tensor | None
    """(B, H) sequential memory (None without seq_memory)."""
    m: Tensor | None
    """(B, H) scene memory m_T; m_0 without scene_memory; None when neither is asked for."""


class TemporalGraph(nn.Module):
    """Temporal attention, time fusion g1 + phi, and the two memory GRUs."""

    def __init__(self, config: ModelConfig) -> None:
        super().__init__()
        h = config.hidden
        self.config = config
        self.attn = DualAttn(h, key_bias=config.key_bias)
        self.time_fuser = ResCatDecoder(h, h, h)
        self.time_encode = TimeEncode(h)
        self.seq_gru = nn.GRUCell(h, h)
        self.scene_gru = nn.GRUCell(h, h)

    def _fuse_time(self, x: Tensor, t: Tensor, index: NodeIndex) -> Tensor:
        """x: (B, N, H), t: (B,) seconds -> x + g1((x + phi(t)) * agent_mask)."""
        b, n, h = x.shape
        flat = x.reshape(b * n, h)
        g1_zero = self.time_fuser(x.new_zeros(1, h))
        agents = flat[index.agent_rows]
        fused = agents + self.time_fuser(agents + self.time_encode(t)[index.agent_scene])
        return (flat + g1_zero).index_copy_(0, index.agent_rows, fused).view(b, n, h)

    def steps(self, x: Tensor, masks: Tensor, step_time_s: Tensor, index: NodeIndex) -> Tensor:
        """Steps 1-2 for every s. x: X^VN (B, N, H); masks: (B, S, N, N) bool step masks
        (``Batch.step_mask``); step_time_s: (B, S) -> (S, B, N, H) features after each step."""
        out = []
        for s in range(masks.shape[1]):
            if self.config.fuse_time:
                x = self._fuse_time(x, step_time_s[:, s], index)
            x = self.attn(x, masks[:, s].unsqueeze(1))
            out.append(x)
        return torch.stack(out)

    def forward(
        self,
        x: Tensor,
        masks: Tensor,
        step_time_s: Tensor,
        index: NodeIndex,
        memory: SceneMemoryEncoder,
        need_m: bool,
    ) -> TemporalState:
        """The whole loop (see :meth:`steps`); ``need_m``: return m_0 even without scene_memory."""
        cfg = self.config
        xs = self.steps(x, masks, step_time_s, index)
        h_seq = None
        if cfg.seq_memory:
            h_seq = x.new_zeros(x.shape[0], x.shape[2])
            for x_s in xs[:, :, 0]:
                h_seq = self.seq_gru(x_s, h_seq)
        m = None
        if cfg.scene_memory:
            pooled = memory.many(torch.cat([x.unsqueeze(0), xs]), index.key_mask, index.node_mask)
            m = pooled[0]
            for p in pooled[1:]:
                m = self.scene_gru(p, m)
        elif need_m:
            m = memory(x, index.key_mask, index.node_mask)
        return TemporalState(xs[-1], h_seq, m)
