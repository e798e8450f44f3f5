"""One scene's facts and slices, as the explorer page lists them beside the scene.

The facts are its row of the scene index (``schemas/derived/scene_index_v1.json``); the slices
are the report's (:func:`~ftgn.modeling.report.slices.slices`), the agent and lane counts binned
at the quartiles of a set of scenes (the split's, from the index; a report's, its own), so a
scene's page and a report over the same scenes put it in the same rows. No torch here:
``ftgn-prep explore`` uses it.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import numpy.typing as npt
import polars as pl

from ftgn.modeling.report import motion
from ftgn.modeling.report.facts import Facts, last_points, scene_facts
from ftgn.modeling.report.slices import bin_codes, bin_labels, count_edges, slices
from ftgn.pipeline.cache.index.columns import scenes_of
from ftgn.pipeline.records import SceneRecord

Rows = list[tuple[str, str]]
"""(name, value) rows, in the order shown."""


def index_row(table: pl.DataFrame, split: str, i: int) -> dict[str, Any]:
    """Row ``i`` of ``split``'s scenes in the index: scene ``i`` of the split's reader."""
    rows = scenes_of(table, split)
    if not 0 <= i < rows.height:
        raise IndexError(f"scene {i} of split {split!r}; the index lists {rows.height}")
    return rows.row(i, named=True)


def _num(x: float | None, unit: str, digits: int = 2) -> str:
    return "—" if x is None else f"{x:.{digits}f} {unit}"


def _yes(x: bool | None) -> str:
    return "—" if x is None else ("yes" if x else "no")


def index_facts(row: dict[str, Any]) -> Rows:
    """The index row's facts in words (— where the index has no value: a test split's future)."""
    return [
        ("city", str(row["city"])),
        ("AGENT speed (last two observed points)", _num(row["agent_speed_mps"], "m/s")),
        ("agents", str(row["num_agents"])), ("lanes", str(row["num_lanes"])),
        ("vectors", str(row["num_vectors"])),
        ("temporal edges (all observed frames)", str(row["num_edges"])),
        ("AGENT heading change", _num(row["agent_heading_change_deg"], "°", 1)),
        ("AGENT final speed", _num(row["agent_final_speed_mps"], "m/s")),
        ("future displacement", _num(row["future_displacement_m"], "m")),
        ("turns", _yes(row["agent_turns"])), ("stops", _yes(row["agent_stops"])),
        ("source file", str(row["source_file"] or "—")),
    ]  # fmt: skip


def one_scene_facts(scene: SceneRecord, dt_s: float) -> Facts:
    """:class:`Facts` of one scene; without a future (a test split) its maneuver and speed
    change are -1, none of the labels."""
    if scene.future_xy.shape[0]:
        return scene_facts([scene], dt_s)
    last2, t2 = last_points([scene])
    none = np.full(1, -1, np.int8)
    return Facts(city=[scene.city], agents=np.array([scene.num_agents], np.int64),
                 lanes=np.array([scene.num_lanes], np.int64),
                 speed_mps=motion.observed_speed_mps(last2, t2), maneuver=none,
                 speed_change=none.copy(), lane_change=np.zeros(1, bool),
                 defect=np.zeros(1, bool))  # fmt: skip


def scene_slices(facts: Facts, agent_counts: npt.ArrayLike, lane_counts: npt.ArrayLike) -> Rows:
    """The report's slice of each kind that the one scene of ``facts`` falls into (— for none),
    its agents and lanes binned as the report bins ``agent_counts`` and ``lane_counts``."""
    counts = {"agents": np.asarray(agent_counts, np.float64),
              "lanes": np.asarray(lane_counts, np.float64)}  # fmt: skip
    out: Rows = []
    for s in slices(facts):
        if s.name in counts:
            edges = count_edges(counts[s.name])
            low = float(counts[s.name].min()) if counts[s.name].size else 0.0
            value = getattr(facts, s.name).astype(np.float64)
            code, labels = int(bin_codes(value, edges)[0]), bin_labels(edges, integer=True, low=low)
        else:
            code, labels = int(s.codes[0]), s.labels
        out.append((s.title, labels[code] if 0 <= code < len(labels) else "—"))
    return out


def flags(facts: Facts) -> Rows:
    """The ground truth's properties the failure kinds use."""
    if facts.maneuver[0] < 0:  # no ground truth
        return [("lane change in the ground truth", "—"), ("data defect", "—")]
    return [("lane change in the ground truth", _yes(bool(facts.lane_change[0]))),
            ("data defect (breaks vehicle bounds)", _yes(bool(facts.defect[0])))]  # fmt: skip


def scene_rows(
    scene: SceneRecord, i: int, table: pl.DataFrame, dt_s: float,
    slice_rows: Sequence[tuple[str, str]] | None = None,
) -> tuple[Rows, Rows]:  # fmt: skip
    """(facts, slices) of scene ``i`` of its split: the index row's facts and the ground truth's
    flags; the slices given (a report's) or binned at the split's quartiles."""
    facts = one_scene_facts(scene, dt_s)
    row = index_row(table, scene.split, i)
    if row["scene_id"] != scene.scene_id:
        raise ValueError(f"index row {i} of {scene.split!r} is scene {row['scene_id']!r}, "
                         f"not {scene.scene_id!r}")  # fmt: skip
    if slice_rows is None:
        split = scenes_of(table, scene.split)
        slice_rows = scene_slices(facts, split["num_agents"].to_numpy(),
                                  split["num_lanes"].to_numpy())  # fmt: skip
    return index_facts(row) + flags(facts), list(slice_rows)
