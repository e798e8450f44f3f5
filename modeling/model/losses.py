"""FTGN's training losses (FTGN_SPEC §3.1; regression head: §6.2).

k* = argmin_k ||goal_k - y_T|| over the detached goals (refined goals, or the regression
trajectories' last points), first index on ties. All terms are means over the batch:
- ``traj``: SmoothL1 (beta 1) between trajectory k* and the T ground-truth points (mean of T*2);
- ``goal``: SmoothL1 (beta 1) between goal k* and y_T (mean of 2), only with ``goal_loss``;
- ``score``: cross entropy of the logits against k* (NLL of the log-softmax for regression);
- ``total`` = traj + goal + score.

The logits go through the model's own probability rule (:func:`.output.score_logits`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import torch
import torch.nn.functional as F
from torch import Tensor

from ftgn.errors import DataError
from ftgn.modeling.model.model_config import ModelConfig
from ftgn.modeling.model.output import ModelOutput, score_logits

if TYPE_CHECKING:  # types only: collate imports the model's config, the model never collates
    from ftgn.modeling.batch import Batch


def best_mode(goals: Tensor, future_xy: Tensor) -> Tensor:
    """goals: (B, K, 2), future_xy: (B, T, 2) -> (B,) int64 k* (first on ties)."""
    dist = torch.linalg.vector_norm(goals.detach() - future_xy[:, None, -1], dim=-1)
    k_star: Tensor = dist.argmin(dim=1)
    return k_star


def ftgn_loss(output: ModelOutput, batch: Batch, config: ModelConfig) -> dict[str, Tensor]:
    """Loss terms (scalars) and their sum under the key ``total``."""
    if not bool(batch.has_future.all()):
        raise DataError("the loss needs the ground-truth future of every scene in the batch")
    future = batch.future_xy
    k_star = best_mode(output.goals, future)
    rows = torch.arange(future.shape[0], device=future.device)
    traj = F.smooth_l1_loss(output.trajectories[rows, k_star], future, beta=1.0)
    if config.goal_loss:
        goal = F.smooth_l1_loss(output.goals[rows, k_star], future[:, -1], beta=1.0)
    else:
        goal = traj.new_zeros(())
    score = F.cross_entropy(score_logits(output.logits, config, training=True), k_star)
    return {"traj": traj, "goal": goal, "score": score, "total": traj + goal + score}
