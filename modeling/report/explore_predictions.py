"""Explorer pages with a model: one scene with the K predictions, their probabilities and the
scene's metrics beside constant velocity (``ftgn explore``), and the pages of a report's worst
scenes (``ftgn eval --report DIR --explore K``), linked from its gallery.

The page itself is :mod:`ftgn.pipeline.explorer.page`'s; this module adds what needs the model: its
predictions (run on the one scene as ``ftgn render`` runs it) and the metrics, by the rules
``ftgn eval`` scores the cache with (a report's pages: the report's own per-scene values).
"""

from __future__ import annotations

import shutil
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl
import torch

from ftgn.modeling.collate import Sample, collate
from ftgn.modeling.evaluate import constant_velocity_scenes, scene_metrics
from ftgn.modeling.metrics import F64
from ftgn.modeling.model import FTGN
from ftgn.modeling.report.collect import REPORT_RULES, ModelScenes
from ftgn.modeling.report.contents import BASELINE, EXPLORE_DIR
from ftgn.modeling.report.scene_facts import scene_rows
from ftgn.modeling.steps import SceneSteps, scene_steps
from ftgn.pipeline.cache.index.scene_index import index_table
from ftgn.pipeline.cache.read.split_reader import CacheSplit
from ftgn.pipeline.explorer.page import prediction_block, scene_payload, with_blocks, write_explorer
from ftgn.pipeline.records import SceneRecord
from ftgn.pipeline.vectors import vectorize

RULES_TEXT = {
    "av1": "argoverse-api's rules: K = 6 (constant velocity: K = 1), a miss beyond 2 m",
    "av2": "Argoverse 2's rules: K = 6 (constant velocity: K = 1), a miss beyond 2 m",
}


def scene_predictions(model: FTGN, scene: SceneRecord) -> tuple[F64, F64]:
    """(K, T, 2) scene-frame trajectories and (K,) probabilities of ``model`` on one scene (a
    batch of one, as ``ftgn render`` runs it)."""
    batch = collate([Sample(scene, vectorize(scene), scene.future_xy)], model.config)
    with torch.no_grad():
        out = model(batch)
    return out.trajectories[0].double().numpy(), out.probabilities[0].double().numpy()


def one_scene_metrics(
    scene: SceneRecord, trajectories: F64, probabilities: F64, steps: SceneSteps, rules: str,
    name: str,
) -> dict[str, dict[str, float]]:  # fmt: skip
    """``name``'s and constant velocity's metrics on one scene, in the city frame as ``ftgn
    eval`` scores a split (none for a scene without a future)."""
    if not scene.future_xy.shape[0]:
        return {}
    pred = scene.to_city(trajectories)[None]
    truth = scene.to_city(scene.future_xy)[None]
    k = trajectories.shape[0]
    model = scene_metrics(rules, pred, truth, probabilities[None], max_guesses=k,
                          horizon=steps.future_steps)  # fmt: skip
    base = constant_velocity_scenes([scene], steps, rules)
    return {name: {k: float(v[0]) for k, v in model.items()},
            BASELINE: {k: float(v[0]) for k, v in base.items()}}  # fmt: skip


def explorer_payload(
    scene: SceneRecord, i: int, cache: CacheSplit, table: pl.DataFrame, *, step_frames: int,
    prediction: Mapping[str, Any] | None = None,
    slice_rows: Sequence[tuple[str, str]] | None = None, links: Sequence[tuple[str, str]] = (),
    title: str | None = None,
) -> dict[str, Any]:  # fmt: skip
    """The page of scene ``i`` of ``cache`` with its facts (``table``: the version's scene
    index), its slices, an optional prediction block and links."""
    dt = scene_steps(cache).dt_s
    facts, slices = scene_rows(scene, i, table, dt, slice_rows)
    base = scene_payload(scene, dt_s=dt, step_frames=step_frames, title=title)
    return with_blocks(base, facts=facts, slices=slices, prediction=prediction, links=links)


def model_page(
    model: FTGN, name: str, cache: CacheSplit, i: int, out: Path, *, rules: str
) -> tuple[Path, dict[str, Any]]:
    """Write scene ``i``'s page with ``model``'s predictions and the scene's metrics by
    ``rules``; returns the path and the prediction block."""
    scene = cache.scene(i)
    traj, prob = scene_predictions(model, scene)
    metrics = one_scene_metrics(scene, traj, prob, scene_steps(cache), rules, name)
    block = prediction_block(name, traj, prob, metrics, RULES_TEXT.get(rules, rules))
    title = f"{scene.scene_id} ({scene.city}, {scene.split}): {traj.shape[0]} predictions"
    payload = explorer_payload(
        scene, i, cache, index_table(cache.store, cache.manifest),
        step_frames=model.config.time_split_size, prediction=block, title=title,
    )  # fmt: skip
    return write_explorer(out, payload), block


def write_report_pages(
    out: Path, data: Mapping[str, Any], model: ModelScenes, cache: CacheSplit, *,
    step_frames: int,
) -> list[Path]:  # fmt: skip
    """One explorer page per scene of ``data``'s ``failures.explored`` (the report's K worst),
    with the report's predictions, per-scene metrics and slices of it; replaces the folder."""
    folder = out / EXPLORE_DIR
    if folder.exists():
        shutil.rmtree(folder)
    explored = data["failures"].get("explored", [])
    if not explored:
        return []
    folder.mkdir(parents=True)
    table = index_table(cache.store, cache.manifest)
    paths = []
    for e in explored:
        traj, prob = model.kept[e["index"]]
        metrics = {model.name: e["metrics"], BASELINE: e["baseline"]}
        block = prediction_block(model.name, traj, prob, metrics, RULES_TEXT[REPORT_RULES])
        title = (f"#{e['rank']} {e['scene_id']}: minFDE₆ {_m(e['metrics'].get('minFDE'))}, "
                 f"{e['failure']}")  # fmt: skip
        payload = explorer_payload(
            cache.scene(e["index"]), e["index"], cache, table, step_frames=step_frames,
            prediction=block, slice_rows=[(str(a), str(b)) for a, b in e["slices"]],
            links=[("report", "../index.html")], title=title,
        )  # fmt: skip
        paths.append(write_explorer(out / e["page"], payload))
    return paths


def _m(x: float | None) -> str:
    return "—" if x is None or not np.isfinite(x) else f"{x:.2f} m"
