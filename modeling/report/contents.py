"""The report's numbers as one JSON-ready dict (``report.json``; the page shows the same dict).

Models are named by the caller; the first is the one the gallery and the worst scenes are of,
the second (``--compare``) is put beside it with the difference (second minus first).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from ftgn.modeling.metrics import ARGOVERSE_K, MISS_THRESHOLD_M
from ftgn.modeling.report import motion
from ftgn.modeling.report.collect import ModelScenes, SceneSet
from ftgn.modeling.report.failures import (
    DEFINITIONS,
    failure_codes,
    failure_counts,
    failure_label,
    worst,
)
from ftgn.modeling.report.slices import (
    SPEED_EDGES_MPS,
    Slice,
    count_bins,
    row,
    slice_table,
    slices,
)
from ftgn.pipeline.cache.index import columns as index

REPORT_VERSION = 1
BASELINE = "constant velocity (K=1)"
SHOWN = ("minADE", "minFDE", "MR", "brier-minFDE")
"""The metrics the page's tables show (report.json holds every metric each model has)."""


def definitions() -> dict[str, Any]:
    """Every threshold the slices and failure kinds use, by name (written into the report)."""
    return {
        "heading_window_steps": index.HEADING_WINDOW_STEPS,
        "min_heading_displacement_m": index.MIN_HEADING_DISPLACEMENT_M,
        "turn_threshold_deg": index.TURN_THRESHOLD_DEG,
        "stop_speed_mps": index.STOP_SPEED_MPS,
        "uturn_threshold_deg": motion.UTURN_THRESHOLD_DEG,
        "speed_change_mps": motion.SPEED_CHANGE_MPS,
        "lane_change_lateral_m": motion.LANE_CHANGE_LATERAL_M,
        "lane_match_radius_m": motion.LANE_MATCH_RADIUS_M,
        "lane_match_max_angle_deg": motion.LANE_MATCH_MAX_ANGLE_DEG,
        "max_speed_mps": motion.MAX_SPEED_MPS,
        "max_accel_mps2": motion.MAX_ACCEL_MPS2,
        "miss_threshold_m": MISS_THRESHOLD_M,
        "speed_bin_edges_mps": list(SPEED_EDGES_MPS),
        "failure_kinds": DEFINITIONS,
    }


EXPLORE_DIR = "explore"
"""The folder of a report's explorer pages (``--explore K``), beside its ``worst/`` gallery."""


def _safe(scene_id: str) -> str:
    return "".join(c if c.isalnum() or c in "-_" else "_" for c in scene_id)


def image_name(rank: int, scene_id: str) -> str:
    """Gallery PNG of the ``rank``-th worst scene (1-based), relative to the report folder."""
    return f"worst/{rank:02d}-{_safe(scene_id)}.png"


def page_name(rank: int, scene_id: str) -> str:
    """Explorer page of the ``rank``-th worst scene (1-based), relative to the report folder."""
    return f"{EXPLORE_DIR}/{rank:02d}-{_safe(scene_id)}.html"


def json_safe(x: Any) -> Any:
    """``x`` with NaN and inf floats as None (JSON has neither) and numpy scalars as Python's."""
    if isinstance(x, dict):
        return {k: json_safe(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [json_safe(v) for v in x]
    if isinstance(x, np.generic):
        x = x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def report_data(
    scenes: SceneSet, models: Sequence[ModelScenes], *, split: str, sources: dict[str, str],
    worst_k: int, explore_k: int = 0,
) -> dict[str, Any]:  # fmt: skip
    """Overall row, slice tables, failure counts per model and the first model's worst scenes
    (the ``explore_k`` worst with an explorer page: :func:`explored`).

    ``sources``: model name -> where it came from (the checkpoint path)."""
    per_scene = {m.name: m.metrics for m in models} | {BASELINE: scenes.baseline}
    compare = (models[0].name, models[1].name) if len(models) > 1 else None
    n = len(scenes.scene_ids)
    f = scenes.facts
    codes = {
        m.name: failure_codes(m.metrics["minFDE"], f.maneuver, m.pred_maneuvers, f.lane_change,
                              f.defect)
        for m in models
    }  # fmt: skip
    first = models[0]
    cuts = slices(f)
    pages = explored(scenes, first, codes[first.name], cuts, explore_k)
    gallery = []
    for rank, i in enumerate(worst(first.metrics["minFDE"], worst_k).tolist(), start=1):
        preds = first.kept.get(i)
        probs = [] if preds is None else preds[1].tolist()
        gallery.append({
            "rank": rank, "index": i, "scene_id": scenes.scene_ids[i], "city": f.city[i],
            "metrics": {k: float(v[i]) for k, v in first.metrics.items()},
            "failure": failure_label(int(codes[first.name][i])),
            "gt_maneuver": motion.MANEUVERS[int(f.maneuver[i])],
            "pred_maneuvers": [motion.MANEUVERS[int(c)] for c in first.pred_maneuvers[i]],
            "probabilities": probs, "lane_change": bool(f.lane_change[i]),
            "data_defect": bool(f.defect[i]), "image": image_name(rank, scenes.scene_ids[i]),
            "explore": pages[rank - 1]["page"] if rank <= len(pages) else None,
        })  # fmt: skip
    out = {
        "report_version": REPORT_VERSION, "split": split, "scenes": n, "k": ARGOVERSE_K,
        "models": [m.name for m in models], "baseline": BASELINE, "sources": sources,
        "compare": list(compare) if compare else None, "shown_metrics": list(SHOWN),
        "overall": row("all scenes", np.ones(n, bool), per_scene, compare, SHOWN),
        "slices": [slice_table(s, per_scene, compare, SHOWN) for s in cuts],
        "failures": {
            "counts": {name: failure_counts(c) for name, c in codes.items()},
            "scenes_with": {"lane change": int(f.lane_change.sum()),
                            "data defect": int(f.defect.sum())},
            "worst": gallery, "explored": pages,
        },
        "definitions": {**definitions(), "agent_bin_edges": list(count_bins(f)[0]),
                        "lane_bin_edges": list(count_bins(f)[1])},
    }  # fmt: skip
    safe: dict[str, Any] = json_safe(out)
    return safe


def explored(
    scenes: SceneSet, model: ModelScenes, codes: np.ndarray, cuts: Sequence[Slice], k: int
) -> list[dict[str, Any]]:
    """The ``k`` worst scenes of ``model`` by minFDE (the gallery's order), each with its
    explorer page, failure kind, metrics, constant velocity's and the report's slices of it."""
    out = []
    for rank, i in enumerate(worst(model.metrics["minFDE"], k).tolist(), start=1):
        out.append({
            "rank": rank, "index": i, "scene_id": scenes.scene_ids[i],
            "page": page_name(rank, scenes.scene_ids[i]),
            "failure": failure_label(int(codes[i])),
            "metrics": {m: float(v[i]) for m, v in model.metrics.items()},
            "baseline": {m: float(v[i]) for m, v in scenes.baseline.items()},
            "slices": [[s.title, s.labels[s.codes[i]] if s.codes[i] >= 0 else "—"] for s in cuts],
        })  # fmt: skip
    return out
