"""The temporal-graph loop with the sequential and scene memories (FTGN_SPEC §2.4).

For each step s (frames s*S .. s*S+S-1 merged):
1. ``X <- X + g1((X + phi(t_s)) * agent_mask)``  (if fuse_time; lanes and padding get g1(0));
2. ``X <- DualAttn_TG(X, A_s)``, rows without an edge attend over the scene's valid nodes
   (``tg_residual``: ``X <- LN(X + DualAttn_TG(X, A_s))``, LayerNorm without parameters);
3. ``h_seq <- GRU_seq(X[:, 0], h_seq)``  (if seq_memory, h_seq starts at 0);
4. ``m <- GRU_scene(Phi_mem(X), m)``  (if scene_memory, m starts at m_0 = Phi_mem(X^VN)).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import torch.nn.functional as F
from torch import Tensor, nn

from ftgn.modeling.model.layers import DualAttn, ResCatDecoder, TimeEncode
from ftgn.modeling.model.memory import SceneMemoryEncoder
from ftgn.modeling.model.model_config import ModelConfig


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
        out: Tensor = (flat + g1_zero).index_copy_(0, index.agent_rows, fused).view(b, n, h)
        return out

    def forward(
        self,
        x: Tensor,
        masks: Tensor,
        step_time_s: Tensor,
        index: NodeIndex,
        memory: SceneMemoryEncoder,
        need_m: bool,
        observe: Callable[[int, Tensor], None] | None = None,
    ) -> TemporalState:
        """x: X^VN (B, N, H); masks: (B, S, N, N) bool step masks (``Batch.step_mask``: edges,
        or the valid nodes for edge-less rows); step_time_s: (B, S); ``need_m``: return m_0
        even without scene_memory (the goal heads' map feature uses it); ``observe(s, X_s)``
        is called after every step (diagnostics)."""
        cfg = self.config
        h_seq = x.new_zeros(x.shape[0], x.shape[2]) if cfg.seq_memory else None
        m = None
        if cfg.scene_memory or need_m:
            m = memory(x, index.key_mask, index.node_mask)  # m_0 = Phi_mem(X^VN)
        for s in range(masks.shape[1]):
            if cfg.fuse_time:
                x = self._fuse_time(x, step_time_s[:, s], index)
            update = self.attn(x, masks[:, s].unsqueeze(1))
            x = F.layer_norm(x + update, x.shape[-1:]) if cfg.tg_residual else update
            if observe is not None:
                observe(s, x)
            if h_seq is not None:
                h_seq = self.seq_gru(x[:, 0], h_seq)
            if cfg.scene_memory:
                m = self.scene_gru(memory(x, index.key_mask, index.node_mask), m)
        return TemporalState(x, h_seq, m)
