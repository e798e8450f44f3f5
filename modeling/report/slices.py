"""Metrics by scene slice: the same per-scene values ``ftgn eval`` averages, averaged per group.

A slice assigns each scene one label; each row is a label's scene count and every model's mean
of every metric over those scenes, in scene order (:class:`MetricAccumulator`), so the row that
holds every scene equals ``ftgn eval``'s numbers bit for bit. With two models a row also holds
their difference (second minus first: negative is better for every shown metric), its paired
standard error and, for the shown metrics, its paired bootstrap 95% interval
(:func:`~ftgn.modeling.intervals.paired_bootstrap`, as ``ftgn ablate`` gives it).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from ftgn.modeling.intervals import paired_bootstrap
from ftgn.modeling.metrics import F64, MetricAccumulator
from ftgn.modeling.report.facts import Facts
from ftgn.modeling.report.motion import MANEUVERS, SPEED_CHANGES

SPEED_EDGES_MPS: tuple[float, ...] = (2.0, 5.0, 10.0, 15.0)
"""AGENT speed at the last observed step: bins [0, 2), [2, 5), [5, 10), [10, 15), >= 15 m/s."""
COUNT_QUANTILES = (0.25, 0.5, 0.75)
"""Agents and lanes in the scene are binned at the report's own quartiles (rounded up to whole
counts): a fixed set of edges left a real, denser set in one bin (every scene ">= 41 agents")."""


def count_edges(counts: npt.ArrayLike) -> tuple[float, ...]:
    """Bin edges of whole counts at :data:`COUNT_QUANTILES` of ``counts``: distinct, each above
    the smallest count (so no bin is empty by construction); () for a single value."""
    values = np.asarray(counts, np.float64)
    if values.size == 0:
        return ()
    low = float(values.min())
    edges = sorted({float(np.ceil(q)) for q in np.quantile(values, COUNT_QUANTILES)})
    return tuple(e for e in edges if e > low)


def count_bins(facts: Facts) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """(agent edges, lane edges) of a report's scenes."""
    return count_edges(facts.agents), count_edges(facts.lanes)


PerScene = Mapping[str, Mapping[str, F64]]
"""Model name -> metric -> (S,) per-scene values, scenes in evaluation order."""


@dataclass(frozen=True, kw_only=True)
class Slice:
    """One way to group scenes: a code per scene (-1: none of the labels) and the labels."""

    name: str
    title: str
    definition: str
    codes: npt.NDArray[np.int64]
    labels: tuple[str, ...]


def bin_codes(values: F64, edges: Sequence[float]) -> npt.NDArray[np.int64]:
    """(S,) bin of each value for bins split at ``edges`` (left-closed); -1 for NaN."""
    codes = np.digitize(values, np.asarray(edges, np.float64)).astype(np.int64)
    out: npt.NDArray[np.int64] = np.where(np.isnan(values), -1, codes)
    return out


def bin_labels(edges: Sequence[float], unit: str = "", integer: bool = False,
               low: float = 0.0) -> tuple[str, ...]:  # fmt: skip
    """Labels of :func:`bin_codes`' bins: "2–5 m/s" (integers: "11–20"), then "≥ 15 m/s"."""

    def num(x: float) -> str:
        return str(int(x)) if integer or float(x).is_integer() else f"{x:g}"

    sfx = f" {unit}" if unit else ""
    lows = [low, *edges]
    out = []
    for lo, hi in zip(lows, edges, strict=False):
        top = hi - 1 if integer else hi
        out.append(f"{num(lo)}–{num(top)}{sfx}")
    out.append(f"≥ {num(lows[-1])}{sfx}")
    return tuple(out)


def slices(facts: Facts) -> list[Slice]:
    """The report's slices of ``facts``' scenes, with their definitions in words."""
    cities = tuple(sorted(set(facts.city)))
    speed = bin_labels(SPEED_EDGES_MPS, "m/s")
    agent_edges, lane_edges = count_bins(facts)
    agent_low = float(np.min(facts.agents)) if len(facts.agents) else 0.0
    lane_low = float(np.min(facts.lanes)) if len(facts.lanes) else 0.0
    return [
        Slice(name="city", title="City", definition="the city of the scene's map",
              codes=np.array([cities.index(c) for c in facts.city], np.int64), labels=cities),
        Slice(name="speed", title="AGENT speed at the last observed step",
              definition="speed over the AGENT's last two observed points (m/s), binned",
              codes=bin_codes(facts.speed_mps, SPEED_EDGES_MPS), labels=speed),
        Slice(name="maneuver", title="Maneuver of the ground-truth future",
              definition="from the heading change and final speed of the future (see below)",
              codes=facts.maneuver.astype(np.int64), labels=MANEUVERS),
        Slice(name="speed_change", title="Speed change over the future",
              definition="final W-step speed of the future minus the last W-step observed speed",
              codes=facts.speed_change.astype(np.int64), labels=SPEED_CHANGES),
        Slice(name="agents", title="Agents in the scene",
              definition="agent nodes (tracks with >= 2 observed points), binned at the "
                         "quartiles of these scenes",
              codes=bin_codes(facts.agents.astype(np.float64), agent_edges),
              labels=bin_labels(agent_edges, integer=True, low=agent_low)),
        Slice(name="lanes", title="Lanes in the scene",
              definition="lane nodes (centerlines in the scene), binned at the quartiles of "
                         "these scenes",
              codes=bin_codes(facts.lanes.astype(np.float64), lane_edges),
              labels=bin_labels(lane_edges, integer=True, low=lane_low)),
    ]  # fmt: skip


def mean_metrics(per_scene: Mapping[str, F64], mask: npt.NDArray[np.bool_]) -> dict[str, float]:
    """Mean of each metric over the scenes ``mask`` selects, in scene order."""
    acc = MetricAccumulator(tuple(per_scene))
    acc.update({k: v[mask] for k, v in per_scene.items()})
    return acc.compute()


def difference(a: Mapping[str, float], b: Mapping[str, float]) -> dict[str, float]:
    """``b - a`` for every metric both hold."""
    return {k: b[k] - a[k] for k in a if k in b}


def row(label: str, mask: npt.NDArray[np.bool_], per_scene: PerScene,
        compare: tuple[str, str] | None,
        interval_metrics: Sequence[str] = ()) -> dict[str, Any]:  # fmt: skip
    """One table row: the label, the scene count, each model's means, and with ``compare``
    (first, second model name) the second's means minus the first's, with the paired standard
    error of each and the bootstrap interval of each of ``interval_metrics``."""
    models = {name: mean_metrics(m, mask) for name, m in per_scene.items()}
    out: dict[str, Any] = {"slice": label, "scenes": int(mask.sum()), "models": models}
    if compare is not None:
        a, b = per_scene[compare[0]], per_scene[compare[1]]
        out["difference"] = difference(models[compare[0]], models[compare[1]])
        out["difference_se"] = paired_se(a, b, mask)
        out["difference_interval"] = paired_intervals(a, b, mask, interval_metrics)
    return out


def paired_intervals(a: Mapping[str, F64], b: Mapping[str, F64], mask: npt.NDArray[np.bool_],
                     metrics: Sequence[str]) -> dict[str, dict[str, float]]:  # fmt: skip
    """The paired bootstrap 95% interval of ``b - a`` of each of ``metrics`` both hold, over the
    scenes ``mask`` selects (none for fewer than two scenes)."""
    if int(mask.sum()) < 2:
        return {}
    return {k: paired_bootstrap(a[k][mask], b[k][mask]).as_dict()
            for k in metrics if k in a and k in b}  # fmt: skip


def paired_se(a: Mapping[str, F64], b: Mapping[str, F64],
              mask: npt.NDArray[np.bool_]) -> dict[str, float]:  # fmt: skip
    """Standard error of the mean per-scene difference ``b - a`` over the scenes ``mask``
    selects (both models score the same scenes, so the pairs cancel the scenes' own spread):
    a difference within about twice this is noise. NaN for fewer than two scenes."""
    out = {}
    for k in a:
        if k not in b:
            continue
        d = (b[k] - a[k])[mask]
        out[k] = float(np.std(d, ddof=1) / np.sqrt(d.size)) if d.size > 1 else math.nan
    return out


def slice_table(s: Slice, per_scene: PerScene, compare: tuple[str, str] | None = None,
                interval_metrics: Sequence[str] = ()) -> dict[str, Any]:  # fmt: skip
    """The rows of one slice, in label order; labels no scene has are left out."""
    rows = [row(label, s.codes == i, per_scene, compare, interval_metrics)
            for i, label in enumerate(s.labels) if bool((s.codes == i).any())]  # fmt: skip
    return {"name": s.name, "title": s.title, "definition": s.definition, "rows": rows}
