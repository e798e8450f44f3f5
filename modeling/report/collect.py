"""The report's one evaluation pass: per-scene metrics of each model (from
:func:`~ftgn.modeling.evaluate.scored_batches`, what ``ftgn eval`` averages), of constant velocity
(:func:`~ftgn.modeling.evaluate.constant_velocity_scenes`), the scenes' facts, the maneuver of
every prediction, and the predictions of the worst scenes for the gallery."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from ftgn.modeling.evaluate import (
    EVAL_BATCH_SIZE,
    constant_velocity_scenes,
    scene_count,
    scored_batches,
)
from ftgn.modeling.metrics import F64
from ftgn.modeling.model import FTGN
from ftgn.modeling.report.facts import Facts, observed_paths, scene_facts
from ftgn.modeling.report.motion import maneuvers
from ftgn.modeling.steps import scene_steps
from ftgn.pipeline.cache.read.split_reader import CacheSplit
from ftgn.pipeline.records import city_to_scene

CHUNK = 256
"""Scenes read at a time for the facts and the baseline."""
REPORT_RULES = "av1"
"""The report's metric rules: argoverse-api's (K = 6, miss > 2 m) for every cache. On an AV2
cache ``ftgn eval`` scores by AV2's rules, so there its table and the report's overall row differ.
"""


@dataclass(frozen=True, kw_only=True)
class ModelScenes:
    """One model's per-scene results on the report's scenes."""

    name: str
    metrics: dict[str, F64]
    """metric -> (S,) values, as :func:`~ftgn.modeling.metrics.batch_metrics` gives them."""
    pred_maneuvers: npt.NDArray[np.int8]
    """(S, K) maneuver code of each prediction."""
    kept: dict[int, tuple[F64, F64]]
    """Scene index -> ((K, T, 2) scene-frame predictions, (K,) probabilities) for the scenes
    with the largest minFDE (as many as asked for)."""


@dataclass(frozen=True, kw_only=True)
class SceneSet:
    """The scenes of a report: ids, facts and the constant-velocity baseline, in order."""

    scene_ids: list[str]
    facts: Facts
    baseline: dict[str, F64]


def _cat(parts: list[dict[str, F64]]) -> dict[str, F64]:
    return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}


def scene_set(cache: CacheSplit, max_scenes: int | None = None) -> SceneSet:
    """Facts and constant-velocity metrics of exactly the scenes ``ftgn eval`` scores."""
    steps = scene_steps(cache)
    n = scene_count(cache, max_scenes)
    ids: list[str] = []
    facts, base = [], []
    for lo in range(0, n, CHUNK):
        records = [cache.scene(i) for i in range(lo, min(lo + CHUNK, n))]
        ids += [r.scene_id for r in records]
        facts.append(scene_facts(records, steps.dt_s))
        base.append(constant_velocity_scenes(records, steps, REPORT_RULES))
    if not ids:
        raise ValueError("no scenes to report on")
    return SceneSet(scene_ids=ids, facts=Facts.concat(facts), baseline=_cat(base))


def score_model(
    name: str, model: FTGN, cache: CacheSplit, *, batch_size: int = EVAL_BATCH_SIZE,
    max_scenes: int | None = None, keep: int = 0, on_batch: Callable[[int], None] | None = None,
) -> ModelScenes:  # fmt: skip
    """``model``'s per-scene results; ``keep``: how many worst scenes' predictions to keep."""
    dt_s = scene_steps(cache).dt_s
    parts: list[dict[str, F64]] = []
    pm: list[npt.NDArray[np.int8]] = []
    kept: dict[int, tuple[float, F64, F64]] = {}
    start = 0
    for p, metrics in scored_batches(
        model, cache, batch_size=batch_size, max_scenes=max_scenes, metric_set=REPORT_RULES
    ):
        b = len(p.scene_ids)
        records = [cache.scene(i) for i in range(start, start + b)]
        scene_pred = np.stack([
            city_to_scene(p.trajectories[j], r.origin_city_xy, r.rotation_rad)
            for j, r in enumerate(records)
        ])  # fmt: skip
        observed, _ = observed_paths(records)
        pm.append(maneuvers(observed, scene_pred, dt_s))
        parts.append(metrics)
        if keep:
            for j in range(b):
                kept[start + j] = (float(metrics["minFDE"][j]), scene_pred[j], p.probabilities[j])
            best = sorted(kept, key=lambda i: (-kept[i][0], i))[:keep]
            kept = {i: kept[i] for i in best}
        start += b
        if on_batch:
            on_batch(b)
    if not parts:
        raise ValueError("no scenes to report on")
    return ModelScenes(
        name=name, metrics=_cat(parts), pred_maneuvers=np.concatenate(pm),
        kept={i: (v[1], v[2]) for i, v in kept.items()},
    )  # fmt: skip
