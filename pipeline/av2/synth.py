"""Synthetic Argoverse 2 motion-forecasting data, in the released file layout.

``write_av2_dataset`` writes ``{train,val,test}/<scenario_id>/scenario_<scenario_id>.parquet``
and ``log_map_archive_<scenario_id>.json`` next to it: 110 steps at 10 Hz (50 observed + 60
future; the test split keeps the 50 observed steps), the columns of ``schemas/av2_scenario.json``
(plus ``map_id`` and ``slice_id``, as released), rows grouped by track in track-id order.

The traffic is the AV1 generator's (:mod:`ftgn.pipeline.av1.synth`: the same road networks,
car-following and signal model, turning focal agents, the ego car nearby), run for 11 s, plus
its roadside actors drawn by kind so that each gets its AV2 object type: parked cars
(``vehicle``), pedestrians (``pedestrian``) and briefly seen clutter (``static``,
``background``, ``riderless_bicycle``). Categories follow the release: FOCAL_TRACK for the focal
track, UNSCORED_TRACK for the ego track ``AV``, SCORED_TRACK for moving vehicles seen at every step
within 30 m of the focal track, UNSCORED_TRACK for other tracks seen at every step,
TRACK_FRAGMENT for the rest. The AV2 cities ``miami`` and ``pittsburgh`` use the AV1 generator's
MIA and PIT networks. Every scene is drawn from a generator seeded by ``(seed, scene index)``.
"""

from __future__ import annotations

import json
import shutil
import uuid
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from ftgn.errors import ConfigError
from ftgn.pipeline.av1.synth import DT, SynthConfig, SynthTrack, city_contexts, scene_tracks
from ftgn.pipeline.av1.synth_traffic import roadside
from ftgn.pipeline.av2.synth_map import local_map
from ftgn.pipeline.config import AV2_FUTURE_STEPS, AV2_OBS_STEPS
from ftgn.pipeline.parallel import ordered_map
from ftgn.pipeline.records import TrackCategory

SPLITS = ("train", "val", "test")
CITIES = {"miami": "MIA", "pittsburgh": "PIT"}
"""AV2 city → the AV1 generator network it is drawn on."""
STEPS = AV2_OBS_STEPS + AV2_FUTURE_STEPS
CLUTTER_TYPES = ("static", "background", "riderless_bicycle")
SCORED_RADIUS_M = 30.0
SYNTH_RECORD = "ftgn-synth.json"

_SCHEMA = pa.schema([
    ("observed", pa.bool_()), ("track_id", pa.string()), ("object_type", pa.string()),
    ("object_category", pa.int64()), ("timestep", pa.int64()), ("position_x", pa.float64()),
    ("position_y", pa.float64()), ("heading", pa.float64()), ("velocity_x", pa.float64()),
    ("velocity_y", pa.float64()), ("scenario_id", pa.string()), ("start_timestamp", pa.float64()),
    ("end_timestamp", pa.float64()), ("num_timestamps", pa.int64()),
    ("focal_track_id", pa.string()), ("city", pa.string()), ("map_id", pa.uint64()),
    ("slice_id", pa.string()),
])  # fmt: skip


@dataclass(frozen=True, kw_only=True)
class Av2SynthConfig:
    """What to generate; frozen so a config fully determines the bytes written."""

    scenes: int = 1000
    seed: int = 0
    split_fractions: tuple[float, float, float] = (0.8, 0.1, 0.1)
    map_seed: int = 0
    miami_fraction: float = 0.5

    def __post_init__(self) -> None:
        self.traffic()  # validates scenes, seeds and fractions

    def traffic(self) -> SynthConfig:
        """The AV1 generator's config for 11 s scenes (its roadside actors are drawn here)."""
        return SynthConfig(
            scenes=self.scenes, seed=self.seed, split_fractions=self.split_fractions,
            map_seed=self.map_seed, steps=STEPS, obs_steps=AV2_OBS_STEPS, max_parked=0,
            max_pedestrians=0, max_clutter=0,
        )  # fmt: skip

    def split_counts(self) -> dict[str, int]:
        c = self.traffic().split_counts()
        return {"train": c["train"], "val": c["val"], "test": c["test_obs"]}


@dataclass(frozen=True, kw_only=True)
class _Actor:
    xy: np.ndarray
    visible: np.ndarray
    object_type: str
    kind: str


def _uuid(rng: np.random.Generator) -> str:
    return str(uuid.UUID(bytes=rng.bytes(16), version=4))


def _actors(city: str, cfg: Av2SynthConfig, index: int) -> tuple[list[_Actor], np.random.Generator]:
    ctx = city_contexts(cfg.map_seed)[CITIES[city]]
    rng = np.random.default_rng([cfg.seed, index])
    tracks: list[SynthTrack] = scene_tracks(ctx, cfg.traffic(), rng)
    actors = [_Actor(xy=t.xy, visible=t.visible, object_type="vehicle", kind=t.kind)
              for t in tracks]  # fmt: skip
    av = tracks[1].xy
    outer = ctx.outer[np.abs(ctx.city.centroid[ctx.outer] - av[0]).max(axis=1) < 70.0]
    parked, peds = int(rng.integers(0, 9)), int(rng.integers(0, 9)) * int(rng.random() < 0.7)
    clutter = int(rng.integers(0, 12))
    for n, kind, obj in ((parked, "parked", "vehicle"), (peds, "ped", "pedestrian"),
                         (clutter, "clutter", "")):  # fmt: skip
        counts = {k: n * (kind == k) for k in ("parked", "ped", "clutter")}
        drawn = roadside(ctx.city, outer, rng, av, parked=counts["parked"],
                         pedestrians=counts["ped"], clutter=counts["clutter"], dt=DT)  # fmt: skip
        for xy, vis in drawn:
            t = obj or str(CLUTTER_TYPES[int(rng.integers(len(CLUTTER_TYPES)))])
            actors.append(_Actor(xy=xy, visible=vis, object_type=t, kind=kind))
    return [a for a in actors if a.visible.any()], rng


def _category(a: _Actor, focal_xy: np.ndarray) -> int:
    if a.kind == "AGENT":
        return int(TrackCategory.FOCAL_TRACK)
    if a.kind == "AV":
        return int(TrackCategory.UNSCORED_TRACK)
    if not a.visible.all():
        return int(TrackCategory.TRACK_FRAGMENT)
    last = AV2_OBS_STEPS - 1
    near = float(np.hypot(*(a.xy[last] - focal_xy[last]))) < SCORED_RADIUS_M
    moving = float(np.hypot(*(a.xy[-1] - a.xy[0]))) > 2.0
    scored = a.object_type == "vehicle" and near and moving
    return int(TrackCategory.SCORED_TRACK if scored else TrackCategory.UNSCORED_TRACK)


def scenario(cfg: Av2SynthConfig, index: int, split: str) -> tuple[str, str, pa.Table, Any]:
    """(scenario id, city, scenario table, map document) of scene ``index``; depends only on
    ``(cfg, index, split)``."""
    pick = np.random.default_rng([cfg.seed, index, 17]).random()
    city = "miami" if pick < cfg.miami_fraction else "pittsburgh"
    actors, rng = _actors(city, cfg, index)
    sid = _uuid(rng)
    ids = rng.choice(np.arange(100_000, 400_000), size=len(actors), replace=False)
    track_ids = [f"{int(i)}" for i in ids]
    track_ids[1] = "AV"
    focal_id = track_ids[0]
    start_ns = float(int(rng.uniform(3.1e17, 3.2e17)) // 1000 * 1000)
    end_ns = start_ns + (STEPS - 1) * DT * 1e9
    map_id = int(rng.integers(10_000, 90_000))
    slice_id = _uuid(rng)
    test = split == "test"
    cols: dict[str, list[Any]] = {f.name: [] for f in _SCHEMA}
    focal_xy = actors[0].xy
    for k in sorted(range(len(actors)), key=lambda j: track_ids[j]):
        a = actors[k]
        vel = np.gradient(a.xy, DT, axis=0)
        heading = np.arctan2(vel[:, 1], vel[:, 0])
        steps = np.flatnonzero(a.visible[: AV2_OBS_STEPS if test else STEPS])
        n = len(steps)
        if n == 0:
            continue
        cat = _category(a, focal_xy)
        cols["observed"] += (steps < AV2_OBS_STEPS).tolist()
        cols["track_id"] += [track_ids[k]] * n
        cols["object_type"] += [a.object_type] * n
        cols["object_category"] += [cat] * n
        cols["timestep"] += steps.tolist()
        cols["position_x"] += a.xy[steps, 0].tolist()
        cols["position_y"] += a.xy[steps, 1].tolist()
        cols["heading"] += heading[steps].tolist()
        cols["velocity_x"] += vel[steps, 0].tolist()
        cols["velocity_y"] += vel[steps, 1].tolist()
    rows = len(cols["track_id"])
    for name, value in (("scenario_id", sid), ("start_timestamp", start_ns),
                        ("end_timestamp", end_ns), ("num_timestamps", STEPS),
                        ("focal_track_id", focal_id), ("city", city), ("map_id", map_id),
                        ("slice_id", slice_id)):  # fmt: skip
        cols[name] = [value] * rows
    around = np.concatenate([focal_xy, actors[1].xy])
    doc = local_map(city_contexts(cfg.map_seed)[CITIES[city]].city, around, cfg.map_seed)
    return sid, city, pa.table(cols, schema=_SCHEMA), doc


@dataclass(frozen=True, kw_only=True)
class Av2SynthSummary:
    out: Path
    scenes_per_split: dict[str, int]
    scenes_per_city: dict[str, int]
    rows: int
    lanes: int
    unchanged: bool = False


def _record(cfg: Av2SynthConfig, summary: Av2SynthSummary) -> dict[str, Any]:
    return {
        "generator": "ftgn-prep synth --format av2",
        "config": {k: list(v) if isinstance(v, tuple) else v for k, v in vars(cfg).items()},
        "scenes_per_split": summary.scenes_per_split,
        "scenes_per_city": summary.scenes_per_city,
        "rows": summary.rows,
        "lanes": summary.lanes,
    }


def _claim(out: Path, cfg: Av2SynthConfig, overwrite: bool) -> Av2SynthSummary | None:
    """Never mix two datasets in one folder (the AV1 generator's rule)."""
    if out.exists() and not out.is_dir():
        raise ConfigError("is a file; expected a folder for the dataset", path=out)
    if not out.is_dir() or not any(out.iterdir()):
        return None
    try:
        record = json.loads((out / SYNTH_RECORD).read_text())
    except (OSError, ValueError):
        record = None
    wanted = _record(cfg, Av2SynthSummary(out=out, scenes_per_split={}, scenes_per_city={},
                                          rows=0, lanes=0))["config"]  # fmt: skip
    if overwrite:
        for name in (*SPLITS, SYNTH_RECORD):
            target = out / name
            if target.is_dir():
                shutil.rmtree(target)
            elif target.exists():
                target.unlink()
        return None
    if isinstance(record, dict) and record.get("config") == wanted:
        return Av2SynthSummary(
            out=out, scenes_per_split=record["scenes_per_split"],
            scenes_per_city=record["scenes_per_city"], rows=record["rows"],
            lanes=record["lanes"], unchanged=True,
        )  # fmt: skip
    held = "another synth" if isinstance(record, dict) else "other files (no synth record)"
    raise ConfigError(
        f"holds {held}; writing here would mix two datasets: choose a new or empty folder, or "
        "pass --overwrite to replace it",
        path=out,
    )


def _scenario_job(cfg: Av2SynthConfig, job: tuple[int, str]) -> tuple[str, str, pa.Table, Any]:
    return scenario(cfg, *job)


def write_av2_dataset(
    out: Path, cfg: Av2SynthConfig, progress: Callable[[int], None] | None = None, *,
    overwrite: bool = False, workers: int = 1,
) -> Av2SynthSummary:  # fmt: skip
    """Write every split; ``progress(n)`` after each batch of ``n`` scenes. ``workers``
    processes generate the scenarios; the files are the same bytes for any number."""
    out = Path(out)
    existing = _claim(out, cfg, overwrite)
    if existing is not None:
        return existing
    counts = cfg.split_counts()
    per_city = dict.fromkeys(CITIES, 0)
    jobs: list[tuple[int, str]] = []
    for split in SPLITS:
        jobs += [(len(jobs) + k, split) for k in range(counts[split])]
    rows = lanes = pending = 0
    made = ordered_map(partial(_scenario_job, cfg), jobs, workers)
    for (_, split), (sid, city, table, doc) in zip(jobs, made, strict=True):
        folder = out / split / sid
        folder.mkdir(parents=True, exist_ok=True)
        pq.write_table(table, folder / f"scenario_{sid}.parquet")
        (folder / f"log_map_archive_{sid}.json").write_text(json.dumps(doc), encoding="utf-8")
        per_city[city] += 1
        rows += table.num_rows
        lanes += len(doc["lane_segments"])
        pending += 1
        if progress is not None and pending >= 16:
            progress(pending)
            pending = 0
    if progress is not None and pending:
        progress(pending)
    summary = Av2SynthSummary(out=out, scenes_per_split=counts, scenes_per_city=per_city,
                              rows=rows, lanes=lanes)  # fmt: skip
    out.mkdir(parents=True, exist_ok=True)
    tmp = out / f".{SYNTH_RECORD}.tmp"
    tmp.write_text(json.dumps(_record(cfg, summary), indent=1, sort_keys=True) + "\n")
    tmp.replace(out / SYNTH_RECORD)
    return summary
