"""Argoverse 2 single-agent metrics: what the AV2 motion-forecasting leaderboard reports.

The AV2 benchmark scores the focal track over a 6 s horizon (60 steps at 10 Hz) and reports
minADE, minFDE and miss rate at K = 1 and K = 6, and brier-minFDE at K = 6
(``av2.datasets.motion_forecasting.eval.metrics`` holds the per-trajectory pieces; the tests
check these numbers against them to 1e-9). Per scene:

1. The K most probable trajectories (stable descending order; all of them when fewer), their
   probabilities renormalized over the kept ones. K = 1 is the most probable trajectory.
2. ``j*``: the first kept trajectory with the smallest final displacement (FDE at step 60).
3. ``minFDE = FDE_{j*}``, ``minADE = ADE_{j*}`` (the ADE of the min-FDE trajectory, as AV2
   defines it), miss = ``minFDE > 2 m``, ``brier-minFDE = minFDE + (1 - p_{j*})^2``.

These are the rules of :func:`~ftgn.modeling.metrics.batch_metrics` at AV2's horizon, so this
module only fixes AV2's constants and names. Without probabilities every trajectory counts as
equally likely (the constant-velocity baseline: one trajectory, probability 1).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ftgn.modeling.metrics import F64, MISS_THRESHOLD_M, batch_metrics
from ftgn.pipeline.config import AV2_FUTURE_STEPS

AV2_K = 6
"""Trajectories the AV2 leaderboard scores per scene."""
AV2_HORIZON = AV2_FUTURE_STEPS
"""Future steps scored (6 s at 10 Hz)."""
AV2_MISS_THRESHOLD_M = MISS_THRESHOLD_M
"""A forecast misses when its final point is farther than this (2 m) from the ground truth's."""

AV2_KEYS: tuple[str, ...] = (
    "minADE", "minFDE", "MR", "brier-minFDE", "minADE1", "minFDE1", "MR1",
)  # fmt: skip
"""K = 6 metrics under the names ``ftgn eval`` uses for AV1, then the K = 1 ones."""


def av2_batch_metrics(
    traj: Any,
    gt: Any,
    probs: Any | None = None,
    *,
    horizon: int = AV2_HORIZON,
    miss_threshold_m: float = AV2_MISS_THRESHOLD_M,
) -> dict[str, F64]:
    """Per-scene AV2 metrics (``{key: (B,) float64}`` over :data:`AV2_KEYS`).

    ``traj`` (B, K, T, 2), ``gt`` (B, T, 2) with T >= ``horizon``, ``probs`` (B, K) or None;
    feed the result to ``MetricAccumulator(AV2_KEYS).update``.
    """
    tr = np.asarray(traj.detach().cpu() if hasattr(traj, "detach") else traj, np.float64)
    if probs is None:
        if tr.ndim != 4:
            raise ValueError(f"traj must be (B, K, T, 2), got {tr.shape}")
        probs = np.full(tr.shape[:2], 1.0 / max(tr.shape[1], 1))
    six, one = (
        batch_metrics(tr, gt, probs, max_guesses=k, horizon=horizon,
                      miss_threshold_m=miss_threshold_m)
        for k in (AV2_K, 1)
    )  # fmt: skip
    out = {k: six[k] for k in ("minADE", "minFDE", "MR", "brier-minFDE")}
    out.update({f"{k}1": one[k] for k in ("minADE", "minFDE", "MR")})
    return out
