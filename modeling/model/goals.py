"""Goal-conditioned heads: proposals, point features, refinement, scoring, completion
(FTGN_SPEC §2.7-§2.10). All scenes at once: points are (B, K, 2).

- proposals P (B, K, 2): map half from f_map and agent half from a (``both``), or one proposer;
- PF(Q) = [d, Q] (B, K, H + 2) with Q detached (§2.8);
- refined goals Y = P + refiner(PF(P)); logits = scorer(PF(Y)); trajectories =
  [completion([PF(Y), a]) (K, T-1, 2), Y] (§2.9, §2.10).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor, nn

from ftgn.modeling.model.layers import CrossAttn, MLPBlock, ResCatDecoder
from ftgn.modeling.model.model_config import ModelConfig


@dataclass(frozen=True)
class GoalOutput:
    trajectories: Tensor
    """(B, K, T, 2) scene frame; the last point is the refined goal."""
    logits: Tensor
    """(B, K) raw scores."""
    goals: Tensor
    """(B, K, 2) refined goals Y."""
    proposals: Tensor
    """(B, K, 2) unrefined proposals P."""


class PointFeature(nn.Module):
    """PF: point subgraph conditioned on the agent, cross attention to the scene, decoder."""

    def __init__(self, hidden: int) -> None:
        super().__init__()
        h, half = hidden, hidden // 2
        self.half_width = half
        self.agent_decoder = ResCatDecoder(3 * h, 3 * h, h)
        self.point_layers = nn.ModuleList([MLPBlock(2, half), MLPBlock(h, half), MLPBlock(h, h)])
        self.goal_attn = CrossAttn(h)
        self.decoder = ResCatDecoder(3 * h, 5 * h, h)

    def agent_context(self, a: Tensor) -> Tensor:
        """a: (B, 3H) -> u (B, H/2): the first half of the agent decoder's output."""
        u: Tensor = self.agent_decoder(a)[:, : self.half_width]
        return u

    def forward(
        self, points: Tensor, a: Tensor, u: Tensor, x_t: Tensor, node_mask: Tensor
    ) -> Tensor:
        """points: (B, K, 2) (detached here), a: (B, 3H), u: (B, H/2), x_t: (B, N, H)
        -> (B, K, H + 2)."""
        q = points.detach()
        k = q.shape[1]
        u_k = u.unsqueeze(1).expand(-1, k, -1)
        e = self.point_layers[0](q)
        e = self.point_layers[1](torch.cat([e, u_k], dim=-1))
        e = self.point_layers[2](torch.cat([e, u_k], dim=-1))
        c = self.goal_attn(e, x_t, node_mask)
        d = self.decoder(torch.cat([a.unsqueeze(1).expand(-1, k, -1), e, c], dim=-1))
        return torch.cat([d, q], dim=-1)


class GoalHead(nn.Module):
    """Proposers, PF, refiner, scorer and trajectory completion."""

    def __init__(self, config: ModelConfig) -> None:
        super().__init__()
        h, k = config.hidden, config.num_modes
        self.config = config
        self.map_proposer: ResCatDecoder | None = None
        self.agent_proposer: ResCatDecoder | None = None
        if config.endpoint_source == "both":
            self.map_proposer = ResCatDecoder(h, h, k)
            self.agent_proposer = ResCatDecoder(h, 3 * h, k)
        elif config.endpoint_source == "agent":
            self.agent_proposer = ResCatDecoder(h, 3 * h, 2 * k)
        else:
            self.map_proposer = ResCatDecoder(h, h, 2 * k)
        self.point_feature = PointFeature(h)
        self.refiner = ResCatDecoder(h, h + 2, 2)
        self.scorer = ResCatDecoder(h, h + 2, 1)
        self.completion = ResCatDecoder(h, 4 * h + 2, 2 * (config.future_steps - 1))

    def propose(self, a: Tensor, f_map: Tensor) -> Tensor:
        """a: (B, 3H), f_map: (B, H) -> P (B, K, 2): map half first, then agent half."""
        parts = []
        if self.map_proposer is not None:
            parts.append(self.map_proposer(f_map))
        if self.agent_proposer is not None:
            parts.append(self.agent_proposer(a))
        return torch.cat(parts, dim=-1).view(a.shape[0], self.config.num_modes, 2)

    def forward(self, a: Tensor, f_map: Tensor, x_t: Tensor, node_mask: Tensor) -> GoalOutput:
        """a: (B, 3H), f_map: (B, H), x_t: (B, N, H), node_mask: (B, N)."""
        b, k = a.shape[0], self.config.num_modes
        proposals = self.propose(a, f_map)
        u = self.point_feature.agent_context(a)
        goals = proposals + self.refiner(self.point_feature(proposals, a, u, x_t, node_mask))
        pf = self.point_feature(goals, a, u, x_t, node_mask)
        logits = self.scorer(pf).squeeze(-1)
        body = self.completion(torch.cat([pf, a.unsqueeze(1).expand(-1, k, -1)], dim=-1))
        trajectories = torch.cat([body.view(b, k, -1, 2), goals.unsqueeze(2)], dim=2)
        return GoalOutput(trajectories, logits, goals, proposals)
