"""The enhanced agent feature and the map feature (FTGN_SPEC §2.5, §2.6).

- ``z = fuser([X_T[:,0] (if tg), G[:,0], m_T (if scene), h_seq (if seq)])``: (B, H);
- ``a = [z, CrossAttn_1(z, valid nodes of X_T), CrossAttn_2(z, lanes of X_T)]``: (B, 3H);
- ``f_map = ResCatDecoder(H, 2H -> H)([m_T, max over lanes of X_T])``: (B, H).

A scene without lanes (never in Argoverse) gets zeros for the lane attention and the lane pool.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

from ftgn.modeling.model.layers import CrossAttn, ResCatDecoder
from ftgn.modeling.model.model_config import ModelConfig


def _lane_keys(lane_mask: Tensor, node_mask: Tensor) -> tuple[Tensor, Tensor]:
    """(B, N) lane mask that is never empty (falls back to all nodes), and (B, 1) has-lane."""
    has_lane = lane_mask.any(dim=1, keepdim=True)
    return lane_mask | (node_mask & ~has_lane), has_lane


class AgentContext(nn.Module):
    """Feature fuser, the two agent-enhancing cross attentions and the map decoder."""

    def __init__(self, config: ModelConfig) -> None:
        super().__init__()
        h = config.hidden
        self.config = config
        self.fuser = ResCatDecoder(2 * h, config.fuser_in, h)
        self.scene_attn = CrossAttn(h)
        self.lane_attn = CrossAttn(h)
        self.map_decoder = ResCatDecoder(h, 2 * h, h)

    def agent_feature(
        self,
        x_t: Tensor,
        g: Tensor,
        m: Tensor | None,
        h_seq: Tensor | None,
        node_mask: Tensor,
        lane_mask: Tensor,
    ) -> Tensor:
        """x_t, g: (B, N, H); m, h_seq: (B, H) or None; masks (B, N) -> a (B, 3H)."""
        cfg = self.config
        parts = [x_t[:, 0]] if cfg.tg else []
        parts.append(g[:, 0])
        if cfg.scene_memory:
            assert m is not None
            parts.append(m)
        if cfg.seq_memory:
            assert h_seq is not None
            parts.append(h_seq)
        z = self.fuser(torch.cat(parts, dim=-1))
        c_scene = self.scene_attn(z.unsqueeze(1), x_t, node_mask).squeeze(1)
        lane_keys, has_lane = _lane_keys(lane_mask, node_mask)
        c_lane = self.lane_attn(z.unsqueeze(1), x_t, lane_keys).squeeze(1) * has_lane
        return torch.cat([z, c_scene, c_lane], dim=-1)

    def map_feature(self, x_t: Tensor, m: Tensor, lane_mask: Tensor) -> Tensor:
        """x_t: (B, N, H), m: (B, H), lane_mask: (B, N) -> f_map (B, H)."""
        pooled = x_t.masked_fill(~lane_mask.unsqueeze(-1), float("-inf")).amax(dim=1)
        pooled = torch.where(lane_mask.any(dim=1, keepdim=True), pooled, 0.0)
        f_map: Tensor = self.map_decoder(torch.cat([m, pooled], dim=-1))
        return f_map
