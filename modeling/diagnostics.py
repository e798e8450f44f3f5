"""How distinct the temporal graph keeps a scene's nodes, step by step.

Repeated attention without a residual drives every node of a scene towards one vector (rank
collapse); then X_T's lanes and agents, which the cross attentions, the map pool and the goal
heads read, hold almost nothing. ``node_spread`` measures it on a batch:

    spread_b = sqrt(mean_i ||x_i - mean_j x_j||^2) / sqrt(mean_i ||x_i||^2)

over the valid nodes i of scene b, averaged over scenes with at least 2 nodes: 0 when all nodes
are equal, about 1 when their differences are as large as the features themselves.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import torch
from torch import Tensor

from ftgn.errors import ConfigError

if TYPE_CHECKING:
    from ftgn.modeling.batch import Batch
    from ftgn.modeling.model import FTGN


@dataclass(frozen=True)
class StepSpread:
    step: str
    """``X^VN`` (the VectorNet input of the loop) or ``s=1`` .. ``s=S``."""
    norm: float
    """Mean L2 norm of the valid nodes' features."""
    spread: float
    """Mean over scenes of spread_b (module docstring)."""


def spread(x: Tensor, node_mask: Tensor) -> tuple[float, float]:
    """x: (B, N, H), node_mask: (B, N) -> (mean node norm, mean spread over scenes)."""
    x = x.detach()
    w = node_mask.unsqueeze(-1).to(x.dtype)
    count = w.sum(dim=1)  # (B, 1)
    mean = (x * w).sum(dim=1) / count.clamp(min=1)
    dev = ((x - mean.unsqueeze(1)).square().sum(-1) * node_mask).sum(1) / count.squeeze(1)
    power = (x.square().sum(-1) * node_mask).sum(1) / count.squeeze(1)
    keep = count.squeeze(1) >= 2
    if not bool(keep.any()):
        raise ConfigError("node spread needs a scene with at least 2 nodes")
    norms = x.norm(dim=-1)[node_mask]
    ratio = (dev[keep] / power[keep].clamp(min=1e-12)).sqrt()
    return float(norms.mean()), float(ratio.mean())


@torch.no_grad()
def node_spread(model: FTGN, batch: Batch) -> list[StepSpread]:
    """The spread of X^VN and of X after every temporal step (the model's own loop)."""
    if not model.config.tg:
        raise ConfigError("the model has no temporal graph (tg is off)", field="tg")
    was_training = model.training
    model.eval()
    g, index = model.static_features(batch)
    rows = [StepSpread("X^VN", *spread(g, batch.node_mask))]

    def observe(s: int, x: Tensor) -> None:
        rows.append(StepSpread(f"s={s + 1}", *spread(x, batch.node_mask)))

    model.temporal(g, batch.step_mask, batch.step_time_s, index, model.memory, False,
                   observe=observe)  # fmt: skip
    model.train(was_training)
    return rows
