"""Evaluation, prediction and the constant-velocity baseline over a cache split.

Metrics are computed in float64 on city-frame trajectories (predictions are mapped back with each
scene's stored transform, the ground truth likewise), by the rules of the cache's dataset: for
Argoverse 1 caches argoverse-api's (``modeling.metrics``: K = the model's modes, p- and brier-
metrics), for Argoverse 2 caches the AV2 leaderboard's (``modeling.metrics_av2``: K = 1 and 6,
miss at 2 m, brier-minFDE), at the cache's horizon.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from functools import partial

import numpy as np
import torch

from ftgn.errors import ConfigError
from ftgn.modeling.baselines import constant_velocity_batch
from ftgn.modeling.batch import Batch
from ftgn.modeling.collate import collate
from ftgn.modeling.data import ShardStream, StreamLoader, make_loader
from ftgn.modeling.metrics import F64, METRIC_KEYS, MetricAccumulator, batch_metrics
from ftgn.modeling.metrics_av2 import AV2_KEYS, av2_batch_metrics
from ftgn.modeling.model import FTGN, ModelConfig
from ftgn.modeling.steps import SceneSteps, scene_steps
from ftgn.pipeline.cache.read.split_reader import CacheSplit
from ftgn.pipeline.records import SceneRecord, scene_to_city

EVAL_BATCH_SIZE = 64
"""Scenes per batch when predicting or scoring: memory only, never the numbers."""

METRIC_SETS: tuple[str, ...] = ("av1", "av2")
"""The metric rules: argoverse-api's (``av1``) or the AV2 leaderboard's (``av2``)."""


def metric_set_of(cache: CacheSplit) -> str:
    """The metric rules of a cache: those of the dataset it was built from."""
    return "av2" if cache.manifest.get("format") == "av2" else "av1"


def metric_keys(metric_set: str) -> tuple[str, ...]:
    """The metric keys of ``metric_set`` (``av1`` or ``av2``), in the order tables show them."""
    return AV2_KEYS if metric_set == "av2" else METRIC_KEYS


def scene_metrics(
    metric_set: str, traj: np.ndarray, gt: np.ndarray, probs: np.ndarray | None, *,
    max_guesses: int, horizon: int,
) -> dict[str, np.ndarray]:  # fmt: skip
    """Per-scene metrics of one batch under ``metric_set`` (``max_guesses`` is AV1's K; AV2
    scores K = 1 and 6)."""
    if metric_set == "av2":
        return av2_batch_metrics(traj, gt, probs, horizon=horizon)
    return batch_metrics(traj, gt, probs, max_guesses=max_guesses, horizon=horizon)


@dataclass(frozen=True)
class Predictions:
    """One batch of predictions in the city frame."""

    scene_ids: tuple[str, ...]
    trajectories: np.ndarray
    """(B, K, T, 2) float64 city frame."""
    probabilities: np.ndarray
    """(B, K) float64."""
    ground_truth: np.ndarray | None
    """(B, T, 2) float64 city frame, None for splits without a future."""


def city_ground_truth(batch: Batch) -> np.ndarray:
    """(B, T, 2) float64 AGENT future mapped back to the city frame."""
    fut = batch.future_xy.numpy().astype(np.float64)
    origin = batch.origin_city_xy.numpy()
    rot = batch.rotation_rad.numpy()
    return np.stack([scene_to_city(fut[b], origin[b], float(rot[b])) for b in range(fut.shape[0])])


def eval_loader(
    cache: CacheSplit, config: ModelConfig, *, batch_size: int, num_workers: int = 0
) -> StreamLoader:
    """Every scene once, in cache order, unaugmented, as collated batches."""
    stream = ShardStream(cache, seed=0, shuffle=False, augment=False)
    return make_loader(stream, batch_size, num_workers, collate_fn=partial(collate, config=config))


def scene_count(cache: CacheSplit, max_scenes: int | None) -> int:
    """How many scenes a ``max_scenes`` limit scores: exactly the first ``max_scenes`` of the
    split (all of them for None, or when the split is shorter)."""
    if max_scenes is None:
        return len(cache)
    if max_scenes < 0:
        raise ConfigError(f"max_scenes must be >= 0, got {max_scenes}", field="max_scenes")
    return min(max_scenes, len(cache))


def eval_batches(
    cache: CacheSplit, config: ModelConfig, *, batch_size: int, num_workers: int = 0,
    max_scenes: int | None = None,
) -> Iterator[Batch]:  # fmt: skip
    """Exactly the first ``max_scenes`` scenes (default: all), in cache order, as the batches
    that a cache holding only those scenes would give: full batches of ``batch_size``, then one
    batch of the rest. The full batches come from the loader (collated in its workers); the rest
    is read from the stream where the loader stopped and collated here, so no scene past the
    limit is scored and the rows of a report (model, baseline, header) count the same scenes."""
    n = scene_count(cache, max_scenes)
    loader = eval_loader(cache, config, batch_size=batch_size, num_workers=num_workers)
    if n == len(cache):
        yield from loader
        return
    full = n // batch_size
    yield from itertools.islice(loader, full)
    rest = itertools.islice(loader.stream.iter_chunks(1, start=full * batch_size), n % batch_size)
    samples = list(rest)
    if samples:
        yield collate(samples, config)


@torch.no_grad()
def predict(
    model: FTGN, cache: CacheSplit, *, batch_size: int = EVAL_BATCH_SIZE, num_workers: int = 0,
    max_scenes: int | None = None, device: str = "cpu",
) -> Iterator[Predictions]:  # fmt: skip
    """Predictions for every scene of ``cache`` (or exactly the first ``max_scenes``)."""
    was_training = model.training
    model.eval()
    try:
        for batch in eval_batches(
            cache, model.config, batch_size=batch_size, num_workers=num_workers,
            max_scenes=max_scenes,
        ):  # fmt: skip
            out = model(batch.to(device))
            gt = city_ground_truth(batch) if bool(batch.has_future.all()) else None
            yield Predictions(
                scene_ids=batch.scene_ids,
                trajectories=out.city_trajectories(batch),
                probabilities=out.probabilities.double().cpu().numpy(),
                ground_truth=gt,
            )
    finally:
        model.train(was_training)


def scored_batches(
    model: FTGN, cache: CacheSplit, *, batch_size: int = EVAL_BATCH_SIZE, num_workers: int = 0,
    max_scenes: int | None = None, device: str = "cpu", metric_set: str | None = None,
) -> Iterator[tuple[Predictions, dict[str, np.ndarray]]]:  # fmt: skip
    """Each batch of :func:`predict` with its per-scene metrics (:func:`scene_metrics` by the rules
    of ``metric_set``, default the cache's; K = the model's modes): the one pass that
    :func:`evaluate` averages and a report slices."""
    cfg, rules = model.config, metric_set or metric_set_of(cache)
    for p in predict(model, cache, batch_size=batch_size, num_workers=num_workers,
                     max_scenes=max_scenes, device=device):  # fmt: skip
        if p.ground_truth is None:
            raise ConfigError(
                f"split {cache.split!r} has no ground truth to evaluate against", field="split"
            )
        yield p, scene_metrics(rules, p.trajectories, p.ground_truth, p.probabilities,
                               max_guesses=cfg.num_modes, horizon=cfg.future_steps)  # fmt: skip


def scene_scores(
    model: FTGN, cache: CacheSplit, *, max_scenes: int | None, batch_size: int = EVAL_BATCH_SIZE
) -> tuple[list[str], dict[str, F64]]:  # fmt: skip
    """Scene ids and per-scene metrics (each (S,)) of ``model`` on ``cache``: the values
    ``ftgn eval`` averages."""
    ids: list[str] = []
    parts: list[dict[str, F64]] = []
    for p, metrics in scored_batches(model, cache, batch_size=batch_size, max_scenes=max_scenes):
        ids.extend(p.scene_ids)
        parts.append(metrics)
    if not parts:
        raise ConfigError(f"split {cache.split!r} has no scenes to score", field="split")
    return ids, {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}


def evaluate(
    model: FTGN, cache: CacheSplit, *, batch_size: int = EVAL_BATCH_SIZE, num_workers: int = 0,
    max_scenes: int | None = None, device: str = "cpu",
    on_batch: Callable[[int], None] | None = None, metric_set: str | None = None,
) -> dict[str, float]:  # fmt: skip
    """minADE/minFDE/MR/brier-minFDE over a split with a future (every scene, or exactly the
    first ``max_scenes``) by the rules of ``metric_set`` (default: the cache's dataset's)."""
    rules = metric_set or metric_set_of(cache)
    acc = MetricAccumulator(metric_keys(rules))
    for p, metrics in scored_batches(model, cache, batch_size=batch_size,
                                     num_workers=num_workers, max_scenes=max_scenes,
                                     device=device, metric_set=rules):  # fmt: skip
        acc.update(metrics)
        if on_batch:
            on_batch(len(p.scene_ids))
    return acc.compute()


def constant_velocity_scenes(
    scenes: Sequence[SceneRecord], steps: SceneSteps, metric_set: str = "av1"
) -> dict[str, F64]:
    """Per-scene metrics of the constant-velocity baseline (K = 1) on ``scenes``, in the city
    frame, at the split's own horizon and frame rate, by the rules of ``metric_set``."""
    obs = np.stack([s.agent_points(0).astype(np.float64) for s in scenes])
    times = np.stack([s.obs_time_s.astype(np.float64) for s in scenes])
    pred = constant_velocity_batch(obs, steps.future_steps, steps.dt_s, obs_time_s=times)
    city_pred = np.stack([s.to_city(p) for s, p in zip(scenes, pred, strict=True)])
    city_gt = np.stack([s.to_city(s.future_xy) for s in scenes])
    return scene_metrics(metric_set, city_pred[:, None], city_gt, None, max_guesses=1,
                         horizon=steps.future_steps)  # fmt: skip


def constant_velocity_metrics(
    cache: CacheSplit, *, max_scenes: int | None = None, metric_set: str | None = None
) -> dict[str, float]:
    """The constant-velocity baseline (K = 1) on the same scenes as :func:`evaluate` (exactly the
    first ``max_scenes``), in the city frame, at the split's own horizon and frame rate
    (:func:`~ftgn.modeling.steps.scene_steps`)."""
    steps = scene_steps(cache)
    rules = metric_set or metric_set_of(cache)
    acc = MetricAccumulator(metric_keys(rules))
    n = scene_count(cache, max_scenes)
    for lo in range(0, n, 256):
        scenes = [cache.scene(i) for i in range(lo, min(lo + 256, n))]
        acc.update(constant_velocity_scenes(scenes, steps, rules))
    return acc.compute()
