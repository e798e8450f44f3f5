"""What the model returns, and the rule that turns its scores into probabilities.

Both the model (:mod:`.ftgn`) and the loss (:mod:`.losses`) import this module, and it imports
neither: the softmax the model reports and the cross entropy the loss takes are one rule.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt
from torch import Tensor

from ftgn.modeling.model.model_config import ModelConfig

if TYPE_CHECKING:  # types only: collate imports the model's config, the model never collates
    from ftgn.modeling.batch import Batch


def score_logits(logits: Tensor, config: ModelConfig, *, training: bool) -> Tensor:
    """The logits whose softmax is the model's distribution: logits / T, except raw logits in
    training when ``temperature_validation`` is set (FTGN_SPEC §2.9)."""
    if training and config.temperature_validation:
        return logits
    return logits / config.temperature


def mode_probabilities(logits: Tensor, config: ModelConfig, *, training: bool) -> Tensor:
    """(B, K) softmax of :func:`score_logits` over the K modes."""
    return score_logits(logits, config, training=training).softmax(dim=-1)


@dataclass(frozen=True, eq=False)
class ModelOutput:
    """What a forward pass returns: K trajectories, their scores and probabilities, the goals."""

    trajectories: Tensor
    """(B, K, T, 2) float32 predicted AGENT futures (m, scene frame)."""
    logits: Tensor
    """(B, K) raw scores (goal scorer or regression logits)."""
    probabilities: Tensor
    """(B, K) softmax(logits / T) in eval mode; training: softmax of the loss's logits."""
    goals: Tensor
    """(B, K, 2) refined goals (goal head) or the trajectories' last points (regression head)."""
    proposals: Tensor | None
    """(B, K, 2) unrefined goal proposals; None for the regression head."""

    def city_trajectories(self, batch: Batch) -> npt.NDArray[np.float64]:
        """(B, K, T, 2) float64 trajectories in the city frame (inverse of the normalization)."""
        xy = self.trajectories.detach().cpu().numpy().astype(np.float64)
        rot = batch.rotation_rad.cpu().numpy()
        c, s = np.cos(rot), np.sin(rot)
        r = np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)  # (B, 2, 2) R(alpha)
        origin = batch.origin_city_xy.cpu().numpy()
        rotated = np.einsum("bktj,bji->bkti", xy, r)
        city: npt.NDArray[np.float64] = rotated + origin[:, None, None, :]
        return city
