"""How sure a model comparison is: seeds' spread and paired bootstrap intervals over scenes.

Two models scored on the same scenes are compared scene by scene (the pairs cancel the scenes'
own spread, as the report's paired standard error does). With several training seeds per model,
the bootstrap resamples both what varies between two honest runs of a comparison: the scenes
(one draw of scene indices shared by both models: the pairing) and each model's seeds (drawn
with replacement, each model on its own), so the interval holds the seed-to-seed spread as well
as the scene sample's. With one seed each it is the plain paired bootstrap over scenes.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

F64 = npt.NDArray[np.float64]

RESAMPLES = 2000
"""Bootstrap resamples: the 2.5% / 97.5% quantiles of 2,000 move by ~1% of the interval's width."""
LEVEL = 0.95


@dataclass(frozen=True, kw_only=True)
class Interval:
    """``b - a`` of one metric: the point estimate and its bootstrap interval."""

    difference: float
    low: float
    high: float

    @property
    def excludes_zero(self) -> bool:
        """The interval lies wholly on one side of 0: the difference is more than noise."""
        return self.low > 0.0 or self.high < 0.0

    def as_dict(self) -> dict[str, float]:
        return {"difference": self.difference, "low": self.low, "high": self.high}


@dataclass(frozen=True, kw_only=True)
class SeedSummary:
    """One metric of one model over its seeds: the mean of the per-seed means and their sd."""

    mean: float
    sd: float
    seeds: int

    def as_dict(self) -> dict[str, float]:
        return {"mean": self.mean, "sd": self.sd, "seeds": self.seeds}


def seed_summary(values: F64) -> SeedSummary:
    """(seeds, scenes) per-scene values: mean over scenes per seed, then their mean and sample
    sd (0 with one seed)."""
    per_seed = np.asarray(values, np.float64).mean(axis=1)
    sd = float(per_seed.std(ddof=1)) if per_seed.size > 1 else 0.0
    return SeedSummary(mean=float(per_seed.mean()), sd=sd, seeds=int(per_seed.size))


def paired_bootstrap(
    a: F64, b: F64, *, resamples: int = RESAMPLES, level: float = LEVEL, seed: int = 0,
    chunk: int = 250,
) -> Interval:  # fmt: skip
    """Interval of ``mean(b) - mean(a)``; ``a`` (seeds_a, S) and ``b`` (seeds_b, S) hold each
    seed's per-scene values over the same S scenes in the same order (a 1-D array is one seed).
    Percentile interval at ``level``; the same ``seed`` gives the same interval."""
    a2, b2 = np.atleast_2d(np.asarray(a, np.float64)), np.atleast_2d(np.asarray(b, np.float64))
    if a2.shape[1] != b2.shape[1]:
        raise ValueError(f"paired values over {a2.shape[1]} and {b2.shape[1]} scenes")
    scenes = a2.shape[1]
    if scenes == 0:
        raise ValueError("no scenes to compare")
    rng = np.random.default_rng(seed)
    stats = np.empty(resamples, np.float64)
    for start in range(0, resamples, chunk):
        r = min(chunk, resamples - start)
        idx = rng.integers(0, scenes, size=(r, scenes))
        mean_a = a2[rng.integers(0, a2.shape[0], size=(r, a2.shape[0]))].mean(axis=1)
        mean_b = b2[rng.integers(0, b2.shape[0], size=(r, b2.shape[0]))].mean(axis=1)
        diff = np.take_along_axis(mean_b - mean_a, idx, axis=1)
        stats[start : start + r] = diff.mean(axis=1)
    tail = (1.0 - level) / 2.0
    low, high = np.quantile(stats, [tail, 1.0 - tail])
    return Interval(difference=float(b2.mean() - a2.mean()), low=float(low), high=float(high))


def compare_models(
    per_scene: Mapping[str, Sequence[Mapping[str, F64]]], reference: str,
    metrics: Sequence[str], *, resamples: int = RESAMPLES, seed: int = 0,
) -> dict[str, dict[str, object]]:  # fmt: skip
    """Per model (name -> one ``{metric: (S,) per-scene values}`` per seed, same scenes): each
    metric's :class:`SeedSummary` and, for every model but ``reference``, its
    :func:`paired_bootstrap` interval against ``reference``."""
    if reference not in per_scene:
        raise ValueError(f"reference {reference!r} is not among {sorted(per_scene)}")

    def stack(name: str, metric: str) -> F64:
        return np.stack([np.asarray(run[metric], np.float64) for run in per_scene[name]])

    out: dict[str, dict[str, object]] = {}
    for name in per_scene:
        summary = {m: seed_summary(stack(name, m)).as_dict() for m in metrics}
        entry: dict[str, object] = {"seeds": len(per_scene[name]), "metrics": summary}
        if name != reference:
            entry["vs_reference"] = {
                m: paired_bootstrap(stack(reference, m), stack(name, m), resamples=resamples,
                                    seed=seed).as_dict()
                for m in metrics
            }  # fmt: skip
        out[name] = entry
    return out
