"""Argoverse forecasting metrics, computed exactly as argoverse-api does (spec §4).

Per scene, in ground-truth order:

1. ``K' = min(max_guesses, K)``.
2. With probabilities: stable descending argsort of ``p`` (ties keep the given order), keep the
   first ``K'``, renormalize by their plain left-to-right sum (no clipping). Without: the first
   ``K'`` trajectories in the given order.
3. ``FDE_j`` at the last of ``horizon`` steps; ``j*`` is the *first* index of the smallest FDE, so
   on an exact tie the more probable trajectory wins.
4. ``minFDE = FDE_{j*}``; ``minADE = ADE_{j*}`` (the ADE of the min-FDE trajectory, not the
   smallest ADE). ADE sums the step errors left to right, then divides by ``horizon``.
5. miss = ``minFDE > miss_threshold_m`` (strict).
6. ``p-minXDE = min(-ln p~_{j*}, -ln 0.05) + minXDE``; ``brier-minXDE = (1 - p~_{j*})^2 + minXDE``;
   ``p-MR = 1`` on a miss, else ``1 - p~_{j*}``.
7. Each metric is the arithmetic mean over scenes.

Everything is float64 (probabilities included: float32 probabilities under NumPy 2 would make
argoverse-api accumulate the brier terms in float32, spec §4). Deliberate, documented deviations at
the last-ulp level: squares are ``d * d`` (correctly rounded) where argoverse-api's ``d ** 2`` goes
through libm ``pow``, which misrounds ~0.1 % of squares by one ulp; sums are plain left-to-right,
which is what ``builtins.sum`` does up to Python 3.11 (3.12+ compensates). NaN FDEs are skipped by
the first-minimum rule as in argoverse-api (``nan < x`` is false); all-NaN gives ``minFDE = inf``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import numpy.typing as npt

from ftgn.pipeline.config import AV1_FUTURE_STEPS

F64 = npt.NDArray[np.float64]

ARGOVERSE_K = 6
"""Trajectories the Argoverse leaderboard scores per scene (``max_guesses``)."""
MISS_THRESHOLD_M = 2.0
"""A forecast misses when its final point is farther than this from the ground truth's."""
LOW_PROB_THRESHOLD = 0.05
"""Probabilities below this are clipped in the p-metrics (argoverse-api's constant)."""

BASE_KEYS: tuple[str, ...] = ("minADE", "minFDE", "MR")
PROB_KEYS: tuple[str, ...] = ("p-minADE", "p-minFDE", "p-MR", "brier-minADE", "brier-minFDE")
METRIC_KEYS: tuple[str, ...] = BASE_KEYS + PROB_KEYS


def _to_f64(x: Any) -> F64:
    """NumPy float64 copy of an array-like (torch tensors included, without importing torch)."""
    if hasattr(x, "detach"):
        x = x.detach().cpu().numpy()
    return np.asarray(x, dtype=np.float64)


def _left_sum(x: F64, axis: int) -> F64:
    """Strict left-to-right sum along ``axis`` (np.sum is pairwise, argoverse-api's is not)."""
    total: F64 = (
        np.sum(x, axis=axis)
        if x.shape[axis] == 0
        else np.take(np.cumsum(x, axis=axis), -1, axis=axis)
    )
    return total


def batch_metrics(
    traj: Any,
    gt: Any,
    probs: Any | None = None,
    *,
    max_guesses: int = ARGOVERSE_K,
    horizon: int = AV1_FUTURE_STEPS,
    miss_threshold_m: float = MISS_THRESHOLD_M,
) -> dict[str, F64]:
    """Per-scene metrics for a batch, vectorized; the same numbers as :func:`forecasting_metrics`.

    Args:
        traj: (B, K, T, 2) predicted trajectories, T >= horizon (same frame as ``gt``).
        gt: (B, T_gt, 2) ground truth, T_gt >= horizon.
        probs: (B, K) scores (any positive scale; renormalized over the kept K'), or None.
        max_guesses: K', the modes scored (the first K' of each scene's, by ``probs`` if given).
        horizon: the future steps scored (30 for Argoverse 1, 60 for Argoverse 2).
        miss_threshold_m: a miss is a final displacement beyond this (2 m in both benchmarks).

    Returns:
        ``{key: (B,) float64}`` for minADE, minFDE, MR (0/1) and, with ``probs``, the p- and
        brier- metrics. Feed it to :meth:`MetricAccumulator.update`.
    """
    tr = _to_f64(traj)
    g = _to_f64(gt)
    if tr.ndim != 4 or tr.shape[-1] != 2:
        raise ValueError(f"traj must be (B, K, T, 2), got {tr.shape}")
    if g.ndim != 3 or g.shape[-1] != 2 or g.shape[0] != tr.shape[0]:
        raise ValueError(f"gt must be (B, T, 2) with B = {tr.shape[0]}, got {g.shape}")
    if max_guesses < 1 or horizon < 1:
        raise ValueError("max_guesses and horizon must be >= 1")
    if tr.shape[2] < horizon or g.shape[1] < horizon:
        raise ValueError(f"need >= {horizon} steps, got traj {tr.shape[2]} and gt {g.shape[1]}")
    b, k = tr.shape[:2]
    if k < 1:
        raise ValueError("need at least one trajectory per scene")
    if b == 0:
        return {n: np.zeros(0) for n in (BASE_KEYS if probs is None else METRIC_KEYS)}
    kk = min(max_guesses, k)
    tr = tr[:, :, :horizon]
    g = g[:, :horizon]

    rows = np.arange(b)
    pn: F64 | None = None
    if probs is not None:
        p = _to_f64(probs)
        if p.shape != (b, k):
            raise ValueError(f"probs must be ({b}, {k}), got {p.shape}")
        order = np.argsort(-p, axis=1, kind="stable")[:, :kk]
        kept = np.take_along_axis(p, order, axis=1)
        pn = kept / _left_sum(kept, axis=1)[:, None]
    else:
        order = np.broadcast_to(np.arange(kk), (b, kk))

    def step_err(pred: F64, ref: F64) -> F64:
        d = pred - ref
        return np.sqrt(d[..., 0] * d[..., 0] + d[..., 1] * d[..., 1])

    # FDE of the kept trajectories in rank order; then the full error of the chosen one only.
    fde = step_err(tr[rows[:, None], order, -1], g[:, None, -1])  # (B, K')
    fde_skip_nan = np.where(np.isnan(fde), np.inf, fde)
    j = np.argmin(fde_skip_nan, axis=1)  # first minimum
    min_fde = fde_skip_nan[rows, j]
    min_ade = _left_sum(step_err(tr[rows, order[rows, j]], g), axis=1) / horizon
    miss = min_fde > miss_threshold_m
    out: dict[str, F64] = {
        "minADE": min_ade,
        "minFDE": min_fde,
        "MR": miss.astype(np.float64),
    }
    if pn is not None:
        pj = pn[rows, j]
        with np.errstate(divide="ignore", invalid="ignore"):
            nll = np.minimum(-np.log(pj), -np.log(LOW_PROB_THRESHOLD))
        brier = (1.0 - pj) * (1.0 - pj)
        out["p-minADE"] = nll + min_ade
        out["p-minFDE"] = nll + min_fde
        out["p-MR"] = np.where(miss, 1.0, 1.0 - pj)
        out["brier-minADE"] = brier + min_ade
        out["brier-minFDE"] = brier + min_fde
    return out


def forecasting_metrics(
    predictions: Mapping[Any, Any],
    ground_truth: Mapping[Any, Any],
    probabilities: Mapping[Any, Any] | None = None,
    *,
    max_guesses: int = ARGOVERSE_K,
    horizon: int = AV1_FUTURE_STEPS,
    miss_threshold_m: float = MISS_THRESHOLD_M,
) -> dict[str, float]:
    """Mean metrics over the scenes of ``ground_truth``, like argoverse-api's
    ``get_displacement_errors_and_miss_rate``.

    ``predictions[k]`` is (K_k, T, 2) (K may differ per scene), ``ground_truth[k]`` (T, 2),
    ``probabilities[k]`` (K_k,). Scenes are grouped by shape and run through
    :func:`batch_metrics` (so both forms agree bit for bit), then averaged in gt order.
    Keys of ``predictions`` absent from ``ground_truth`` are ignored.
    """
    keys = list(ground_truth)
    if not keys:
        raise ValueError("ground_truth is empty")
    groups: dict[tuple[tuple[int, ...], tuple[int, ...]], list[int]] = {}
    trajs: list[F64] = []
    gts: list[F64] = []
    for i, key in enumerate(keys):
        if key not in predictions:
            raise KeyError(f"no prediction for scene {key!r}")
        t = _to_f64(predictions[key])
        g = _to_f64(ground_truth[key])
        if t.ndim != 3 or g.ndim != 2:
            raise ValueError(f"scene {key!r}: want (K, T, 2) and (T, 2), got {t.shape}, {g.shape}")
        trajs.append(t)
        gts.append(g)
        groups.setdefault((t.shape, g.shape), []).append(i)

    n = len(keys)
    with_p = probabilities is not None
    names = METRIC_KEYS if with_p else BASE_KEYS
    per_scene = {name: np.empty(n, np.float64) for name in names}
    for idx in groups.values():
        p = None
        if probabilities is not None:
            p = np.stack([_to_f64(probabilities[keys[i]]) for i in idx])
        res = batch_metrics(
            np.stack([trajs[i] for i in idx]),
            np.stack([gts[i] for i in idx]),
            p,
            max_guesses=max_guesses,
            horizon=horizon,
            miss_threshold_m=miss_threshold_m,
        )
        for name in names:
            per_scene[name][idx] = res[name]
    # builtins.sum over Python floats in gt order: what argoverse-api does.
    return {name: sum(per_scene[name].tolist()) / n for name in names}


class MetricAccumulator:
    """Running per-metric sums and counts over batches; mergeable across DDP ranks.

    Summation is left to right over scenes in update order, so one accumulator fed scenes in gt
    order reproduces :func:`forecasting_metrics` exactly (on Python <= 3.11). The state is a
    (2, M) float64 array ``[sums; counts]`` in ``self.keys`` order: all-reduce it (sum) and
    :meth:`load_state` the result, or :meth:`merge` another accumulator's state.
    """

    def __init__(self, keys: Sequence[str] = METRIC_KEYS) -> None:
        self.keys: tuple[str, ...] = tuple(keys)
        self._sums = [0.0] * len(self.keys)
        self._counts = [0] * len(self.keys)

    def update(self, per_scene: Mapping[str, Any]) -> None:
        """Add per-scene values (e.g. the output of :func:`batch_metrics`); unknown keys fail."""
        for name, values in per_scene.items():
            try:
                m = self.keys.index(name)
            except ValueError:
                raise KeyError(
                    f"unknown metric {name!r}; accumulator keys are {self.keys}"
                ) from None
            vals = _to_f64(values).reshape(-1).tolist()
            s = self._sums[m]
            for v in vals:
                s += v
            self._sums[m] = s
            self._counts[m] += len(vals)

    def compute(self) -> dict[str, float]:
        """Means of every metric seen at least once (absent prob keys are left out)."""
        return {
            name: self._sums[m] / self._counts[m]
            for m, name in enumerate(self.keys)
            if self._counts[m] > 0
        }

    def state(self) -> F64:
        """(2, M) float64 ``[sums; counts]``; counts stay exact in float64 up to 2**53."""
        return np.array([self._sums, self._counts], dtype=np.float64)

    def load_state(self, state: Any) -> None:
        """Replace the totals with ``state`` (e.g. an all-reduced :meth:`state`)."""
        st = _to_f64(state)
        if st.shape != (2, len(self.keys)):
            raise ValueError(f"state must be (2, {len(self.keys)}), got {st.shape}")
        self._sums = st[0].tolist()
        self._counts = [int(c) for c in st[1].tolist()]

    def merge(self, other: MetricAccumulator | Any) -> None:
        """Add another accumulator (same keys) or its :meth:`state`."""
        if isinstance(other, MetricAccumulator):
            if other.keys != self.keys:
                raise ValueError("cannot merge accumulators with different keys")
            other = other.state()
        st = _to_f64(other)
        if st.shape != (2, len(self.keys)):
            raise ValueError(f"state must be (2, {len(self.keys)}), got {st.shape}")
        self.load_state(self.state() + st)

    def reset(self) -> None:
        """Forget every update."""
        self._sums = [0.0] * len(self.keys)
        self._counts = [0] * len(self.keys)
