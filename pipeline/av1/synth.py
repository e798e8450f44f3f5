"""Synthetic Argoverse 1 motion-forecasting data, in the released file layout.

``write_dataset`` writes ``map_files/pruned_argoverse_{MIA_10316,PIT_10314}_vector_map.xml`` and
``{train,val}/data/<id>.csv`` (observed + future steps) and ``test_obs/data/<id>.csv`` (observed
steps only), at the Argoverse 1 counts and frame rate of ``pipeline/config.py``. Every scene is
drawn from a generator seeded by ``(seed, scene index)``, so files are byte-identical for a
config whatever the order or subset of scenes written.
"""

from __future__ import annotations

import json
import math
import os
import shutil
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from functools import lru_cache, partial
from pathlib import Path
from typing import Any

import numpy as np

from ftgn.errors import ConfigError
from ftgn.pipeline.av1.synth_roads import CONTROL_NONE, CityMap, build_city
from ftgn.pipeline.av1.synth_traffic import (
    Route,
    Signals,
    Vehicle,
    build_route,
    roadside,
    simulate,
    visibility,
)
from ftgn.pipeline.config import AV1_CITIES, AV1_FUTURE_STEPS, AV1_OBS_STEPS, FRAME_RATE_HZ
from ftgn.pipeline.parallel import ordered_map

HEADER = "TIMESTAMP,TRACK_ID,OBJECT_TYPE,X,Y,CITY_NAME\n"
AV_TRACK_ID = "00000000-0000-0000-0000-000000000000"
SPLITS = ("train", "val", "test_obs")
DT = 1.0 / FRAME_RATE_HZ
"""Seconds between two recorded steps."""
WARMUP_STEPS = 20
"""Steps simulated before the first recorded one, so traffic has settled (not a window size)."""
F64 = np.ndarray


@dataclass(frozen=True, kw_only=True)
class SynthConfig:
    """What to generate; frozen so a config fully determines the bytes written."""

    scenes: int = 1000
    seed: int = 0
    split_fractions: tuple[float, float, float] = (0.8, 0.1, 0.1)
    map_seed: int = 0
    """The city networks depend on this only, so datasets of different seeds share maps."""
    mia_fraction: float = 0.52
    steps: int = AV1_OBS_STEPS + AV1_FUTURE_STEPS
    obs_steps: int = AV1_OBS_STEPS
    turn_scenarios: float = 0.65
    """Fraction of scenes whose AGENT starts on an intersection approach with a planned turn."""
    stationary_agent: float = 0.03
    max_vehicles: int = 24
    max_parked: int = 8
    max_pedestrians: int = 6
    max_clutter: int = 8
    """Short OTHERS tracks (1–5 points): objects seen only briefly."""
    profile: str = "demo"
    """The city maps: ``demo`` (a few thousand lane segments a city) or ``dense`` (over 10,000).
    :meth:`of_profile` also sets the traffic of each profile."""

    @classmethod
    def of_profile(cls, profile: str, **fields: Any) -> SynthConfig:
        """A config with ``profile``'s maps and traffic (:data:`PROFILES`); ``fields`` win."""
        if profile not in PROFILES:
            raise ConfigError(
                f"unknown profile {profile!r}; expected one of {sorted(PROFILES)}", field="profile"
            )
        return cls(**{**PROFILES[profile], "profile": profile, **fields})

    def __post_init__(self) -> None:
        if self.profile not in PROFILES:
            raise ConfigError(
                f"unknown profile {self.profile!r}; expected one of {sorted(PROFILES)}",
                field="profile",
            )
        if self.scenes < 0:
            raise ConfigError("scenes must be >= 0", field="scenes")
        if self.seed < 0 or self.map_seed < 0:
            raise ConfigError("seed and map_seed must be >= 0", field="seed")
        fr = self.split_fractions
        if len(fr) != 3 or min(fr) < 0 or not math.isclose(sum(fr), 1.0, abs_tol=1e-6):
            raise ConfigError(
                "split_fractions: three values >= 0 summing to 1", field="split_fractions"
            )
        if self.steps < 10:
            raise ConfigError("steps must be >= 10", field="steps")
        if not 0 < self.obs_steps <= self.steps:
            raise ConfigError("need 0 < obs_steps <= steps", field="obs_steps")

    def split_counts(self) -> dict[str, int]:
        n = self.scenes
        if n < 3:
            return {"train": n, "val": 0, "test_obs": 0}
        val = max(1, round(n * self.split_fractions[1]))
        test = max(1, round(n * self.split_fractions[2]))
        train = n - val - test
        if train < 1:
            train, val, test = 1, max(1, (n - 1) // 2), n - 1 - max(1, (n - 1) // 2)
        return {"train": train, "val": val, "test_obs": test}


PROFILES: dict[str, dict[str, Any]] = {
    "demo": {},
    "dense": {"max_vehicles": 46, "max_parked": 12, "max_pedestrians": 8, "max_clutter": 10},
}
"""Traffic of each profile, over the :class:`SynthConfig` defaults (which are the demo's). The
dense profile is the held-out distribution of issue #15: about 23 agents and 107 lanes a scene."""


def config_json(config: SynthConfig) -> dict[str, Any]:
    """The config as the synth record holds it; the demo profile is left out, so a demo synth's
    record is the same as before profiles existed."""
    out: dict[str, Any] = json.loads(json.dumps(asdict(config)))
    if out["profile"] == "demo":
        del out["profile"]
    return out


@dataclass(frozen=True, kw_only=True)
class SynthSummary:
    """What ``write_dataset`` wrote (for the CLI's report)."""

    out: Path
    map_files: dict[str, Path]
    lanes_per_city: dict[str, int]
    scenes_per_split: dict[str, int]
    scenes_per_city: dict[str, int]
    rows: int
    unchanged: bool = False
    """True when ``out`` held this very synth already and nothing was written."""


SYNTH_RECORD = "ftgn-synth.json"
"""The record of what ``write_dataset`` generated in a folder (its config and summary), written
last: a folder with it holds one complete synth, and the same synth again is a no-op."""


@dataclass(eq=False)
class SynthTrack:
    track_id: str
    kind: str
    xy: F64
    visible: F64


@dataclass(eq=False)
class CityContext:
    """Per-city lookups the scene sampler needs repeatedly."""

    city: CityMap
    turn_approaches: dict[str, F64] = field(default_factory=dict)
    outer: F64 = field(default_factory=lambda: np.zeros(0, np.int64))

    def __post_init__(self) -> None:
        c = self.city
        for turn in ("LEFT", "RIGHT", "NONE"):
            self.turn_approaches[turn] = np.array(
                [k for k in c.approach_idx if any(c.turn[s] == turn for s in c.succ[k])], np.int64
            )
        self.outer = np.array([k for k in c.road_lane_idx if c.right[k] < 0], np.int64)


def _vehicle(
    city: CityMap,
    lane: int,
    s: float,
    rng: np.random.Generator,
    signals: Signals,
    horizon: float,
    *,
    prefer: str | None = None,
    stationary: bool = False,
    lane_change: float = 0.15,
) -> Vehicle:
    base = {1: 11.0, 2: 14.0, 3: 16.5}[min(city.road_lanes[lane], 3)]
    v_des = float(np.clip(base * rng.normal(1.0, 0.14), 4.0, 21.0))
    truck = rng.random() < 0.07
    route: Route = build_route(
        city,
        lane,
        s + (1.25 * v_des + 3.0) * horizon + 30.0,
        rng,
        signals,
        prefer=prefer,
        lane_change=lane_change,
    )
    v_init = v_des * rng.uniform(0.45, 1.0) * (0.6 if city.node[lane] >= 0 else 1.0)
    return Vehicle(
        route=route,
        s0=s,
        v_init=v_init,
        v_des=v_des,
        a_max=float(rng.uniform(1.0, 2.6)),
        b_comf=float(rng.uniform(1.5, 3.0)),
        headway=float(rng.uniform(0.9, 1.8)),
        gap_min=float(rng.uniform(1.5, 3.0)),
        a_lat=float(rng.uniform(1.8, 3.2)),
        length=float(rng.uniform(8.0, 12.0) if truck else rng.uniform(4.2, 5.2)),
        stationary=stationary,
    )


def _track_ids(rng: np.random.Generator, n: int) -> list[str]:
    """AV1's two styles: zero-padded counters (most logs) or random UUIDs."""
    if rng.random() < 0.7:
        nums = rng.choice(99_000, size=n, replace=False) + 1000
        return [f"00000000-0000-0000-0000-{int(k):012d}" for k in nums]
    out = []
    for _ in range(n):
        h = rng.bytes(16).hex()
        out.append(f"{h[:8]}-{h[8:12]}-4{h[13:16]}-{'89ab'[int(h[16], 16) % 4]}{h[17:20]}-{h[20:]}")
    return out


def _place(
    city: CityMap, lanes: F64, rng: np.random.Generator, taken: list[F64], clearance: float
) -> tuple[int, float, F64] | None:
    """A random free spot (lane, arc position, xy) at least ``clearance`` from all ``taken``."""
    for _ in range(6):
        lane = int(lanes[int(rng.integers(len(lanes)))])
        s = float(rng.uniform(0.0, city.cum[lane][-1]))
        xy, _ = city.point_at(lane, s)
        if all(float(np.hypot(*(xy - q))) > clearance for q in taken):
            return lane, s, xy
    return None


def scene_tracks(ctx: CityContext, cfg: SynthConfig, rng: np.random.Generator) -> list[SynthTrack]:
    """AGENT (often heading into an intersection to turn), AV nearby, traffic, roadside."""
    city, steps = ctx.city, cfg.steps
    signals = Signals(rng)
    horizon = (WARMUP_STEPS + steps) * DT
    prefer = None
    if rng.random() < cfg.turn_scenarios:
        prefer = str(rng.choice(["LEFT", "RIGHT", "NONE"], p=[0.4, 0.35, 0.25]))
        pool = ctx.turn_approaches[prefer]
        lane = int(pool[int(rng.integers(len(pool)))])
        for _ in range(int(rng.random() < 0.3)):
            if city.node[lane] < 0 and len(city.pred[lane]) == 1:
                lane = city.pred[lane][0]
    else:
        lane = int(city.road_lane_idx[int(rng.integers(len(city.road_lane_idx)))])
    s = float(rng.uniform(0.0, city.cum[lane][-1]))
    agent_xy, agent_dir = city.point_at(lane, s)
    still = rng.random() < cfg.stationary_agent
    vehicles = [
        _vehicle(
            city, lane, s, rng, signals, horizon, prefer=prefer, stationary=still, lane_change=0.2
        )
    ]
    taken = [agent_xy]
    cand = None
    if rng.random() < 0.55:
        near = city.lanes_near(agent_xy, 45.0)
        for _ in range(12):
            cand = _place(city, near, rng, taken, 9.0)
            if cand is None:
                continue
            aligned = float(np.dot(city.point_at(cand[0], cand[1])[1], agent_dir)) > 0.7
            if aligned or rng.random() < 0.25:
                break
    if cand is None:  # the AV rides behind the AGENT
        gap = float(rng.uniform(10.0, 30.0))
        if s >= gap or not city.pred[lane]:
            back_lane, back = lane, max(s - gap, 0.0)
        else:
            back_lane = city.pred[lane][int(rng.integers(len(city.pred[lane])))]
            back = max(float(city.cum[back_lane][-1]) - (gap - s), 0.0)
        cand = (back_lane, back, city.point_at(back_lane, back)[0])
    vehicles.append(_vehicle(city, cand[0], cand[1], rng, signals, horizon))
    av_xy = cand[2]
    taken.append(av_xy)
    around = city.lanes_near(av_xy, 75.0)
    for _ in range(int(rng.integers(2, cfg.max_vehicles + 1))):
        got = _place(city, around, rng, taken, 7.5)
        if got is not None:
            taken.append(got[2])
            vehicles.append(
                _vehicle(
                    city, got[0], got[1], rng, signals, horizon, stationary=rng.random() < 0.02
                )
            )
    xy = simulate(city, vehicles, steps, DT, WARMUP_STEPS, rng)
    av = xy[1]
    tracks = [
        SynthTrack(
            "",
            "AGENT",
            xy[0] + rng.normal(0, rng.uniform(0.03, 0.08), (steps, 2)),
            np.ones(steps, bool),
        ),
        SynthTrack(AV_TRACK_ID, "AV", av + rng.normal(0, 0.015, (steps, 2)), np.ones(steps, bool)),
    ]
    for k in range(2, len(vehicles)):
        dist = np.hypot(*(xy[k] - av).T)
        noisy = xy[k] + rng.normal(0, rng.uniform(0.03, 0.1), (steps, 2))
        tracks.append(SynthTrack("", "OTHERS", noisy, visibility(rng, dist, steps)))
    outer = ctx.outer[np.abs(city.centroid[ctx.outer] - av[0]).max(axis=1) < 70.0]
    n_ped = int(rng.integers(0, cfg.max_pedestrians + 1)) * int(rng.random() < 0.6)
    side = roadside(
        city,
        outer,
        rng,
        av,
        parked=int(rng.integers(0, cfg.max_parked + 1)),
        pedestrians=n_ped,
        clutter=int(rng.integers(0, cfg.max_clutter + 1)),
        dt=DT,
    )
    tracks += [SynthTrack("", "OTHERS", xy, vis) for xy, vis in side]
    ids = _track_ids(rng, len(tracks) - 1)
    for tr, tid in zip([tracks[0], *tracks[2:]], ids, strict=True):
        tr.track_id = tid
    return [tr for tr in tracks if tr.visible.any()]


def _has_control(city: CityMap, lane: int) -> bool:
    return city.node[lane] >= 0 and city.node_control[city.node[lane]] != CONTROL_NONE


def map_xml(city: CityMap) -> str:
    """The city's ``pruned_argoverse_*_vector_map.xml`` text (nodes first, then ways)."""
    ids = city.lane_id
    out = ["<ArgoverseVectorMap>\n"]
    refs: list[range] = []
    nid = 0
    for pts in city.pts:
        out.extend(
            f'  <node id="{nid + k}" x="{x!r}" y="{y!r}" />\n'
            for k, (x, y) in enumerate(pts.tolist())
        )
        refs.append(range(nid, nid + len(pts)))
        nid += len(pts)

    def opt(k: int) -> str:
        return "None" if k < 0 else str(ids[k])

    for lane in range(city.n_lanes):
        out.append(f'  <way lane_id="{ids[lane]}">\n')
        out.append(f'    <tag k="has_traffic_control" v="{_has_control(city, lane)}" />\n')
        out.append(f'    <tag k="turn_direction" v="{city.turn[lane]}" />\n')
        out.append(f'    <tag k="is_intersection" v="{city.node[lane] >= 0}" />\n')
        out.append(f'    <tag k="l_neighbor_id" v="{opt(city.left[lane])}" />\n')
        out.append(f'    <tag k="r_neighbor_id" v="{opt(city.right[lane])}" />\n')
        out.extend(f'    <nd ref="{r}" />\n' for r in refs[lane])
        out.extend(f'    <tag k="predecessor" v="{ids[p]}" />\n' for p in city.pred[lane])
        out.extend(f'    <tag k="successor" v="{ids[s]}" />\n' for s in city.succ[lane])
        out.append("  </way>\n")
    out.append("</ArgoverseVectorMap>\n")
    return "".join(out)


def map_file_name(city: CityMap) -> str:
    return f"pruned_argoverse_{city.name}_{city.map_id}_vector_map.xml"


def write_map(city: CityMap, map_dir: Path) -> Path:
    map_dir.mkdir(parents=True, exist_ok=True)
    path = map_dir / map_file_name(city)
    path.write_text(map_xml(city), encoding="utf-8")
    return path


@lru_cache(maxsize=4)
def city_contexts(map_seed: int, profile: str = "demo") -> dict[str, CityContext]:
    """Both cities' networks; cached because building them costs seconds."""
    return {name: CityContext(build_city(name, map_seed, profile)) for name in AV1_CITIES}


def city_maps(config: SynthConfig) -> dict[str, CityMap]:
    return {name: ctx.city for name, ctx in city_contexts(config.map_seed, config.profile).items()}


def scene_text(config: SynthConfig, index: int, steps: int | None = None) -> tuple[str, str]:
    """(city, CSV text) of scene ``index``: the first ``steps`` steps of its sequence.

    Depends only on ``(config, index)``, never on which other scenes were generated.
    """
    steps = config.steps if steps is None else steps
    pick = np.random.default_rng([config.seed, index, 17]).random()
    ctx = city_contexts(config.map_seed, config.profile)[
        "MIA" if pick < config.mia_fraction else "PIT"
    ]
    rng = np.random.default_rng([config.seed, index])
    tracks = scene_tracks(ctx, config, rng)
    t0 = rng.uniform(315_966_000.0, 315_985_000.0)
    jitter = np.clip(rng.normal(0.0, 0.0008, config.steps), -0.002, 0.002)
    stamps = [repr(float(x)) for x in t0 + DT * np.arange(config.steps) + jitter][:steps]
    city = ctx.city.name
    per_step: list[list[str]] = [[] for _ in range(steps)]
    for k in rng.permutation(len(tracks)).tolist():
        tr = tracks[k]
        xs, ys = tr.xy[:steps, 0].tolist(), tr.xy[:steps, 1].tolist()
        mid = f",{tr.track_id},{tr.kind},"
        for i in np.flatnonzero(tr.visible[:steps]).tolist():
            per_step[i].append(f"{stamps[i]}{mid}{xs[i]:.4f},{ys[i]:.4f},{city}\n")
    return city, HEADER + "".join("".join(rows) for rows in per_step)


def sequence_ids(cfg: SynthConfig) -> np.ndarray:
    """Unique random positive ints, one per scene (as the release's file stems)."""
    rng = np.random.default_rng([cfg.seed, 1_000_003])
    return rng.choice(max(4 * cfg.scenes, 100), size=cfg.scenes, replace=False) + 1


def synth_record(config: SynthConfig, summary: SynthSummary) -> dict[str, Any]:
    """The JSON of :data:`SYNTH_RECORD`: the config (all that determines the bytes) and what it
    made; no time stamps, so the same synth writes the same record."""
    return {
        "generator": "ftgn-prep synth",
        "config": config_json(config),
        "scenes_per_split": summary.scenes_per_split,
        "scenes_per_city": summary.scenes_per_city,
        "lanes_per_city": summary.lanes_per_city,
        "map_files": {c: p.name for c, p in summary.map_files.items()},
        "rows": summary.rows,
    }


def read_synth_record(out: Path) -> dict[str, Any] | None:
    """``out``'s :data:`SYNTH_RECORD`, or None when it has none (or one that does not parse)."""
    try:
        record = json.loads((out / SYNTH_RECORD).read_text())
    except (OSError, ValueError):
        return None
    return record if isinstance(record, dict) else None


def describe(config: dict[str, Any]) -> str:
    profile = config.get("profile", "demo")
    text = f"{config.get('scenes')} scenes, seed {config.get('seed')}"
    return text if profile == "demo" else f"{text}, profile {profile}"


def claim_output(out: Path, config: SynthConfig, *, overwrite: bool) -> SynthSummary | None:
    """Never mix two datasets in one folder: ``out`` must be new or empty, or hold exactly this
    synth (then the summary of what is there: nothing to write), or ``overwrite`` is set (then
    what a synth writes goes first). Anything else is refused (exit 2)."""
    if out.exists() and not out.is_dir():
        raise ConfigError("is a file; expected a folder for the dataset", path=out)
    if not out.is_dir() or not any(out.iterdir()):
        return None
    record = read_synth_record(out)
    wanted = config_json(config)
    if overwrite:
        for name in (*SPLITS, "map_files", SYNTH_RECORD):
            target = out / name
            if target.is_dir():
                shutil.rmtree(target)
            elif target.exists():
                target.unlink()
        return None
    if record is not None and record.get("config") == wanted:
        return SynthSummary(
            out=out,
            map_files={c: out / "map_files" / n for c, n in record["map_files"].items()},
            lanes_per_city=record["lanes_per_city"],
            scenes_per_split=record["scenes_per_split"],
            scenes_per_city=record["scenes_per_city"],
            rows=record["rows"],
            unchanged=True,
        )
    if record is not None:
        held = f"another synth ({describe(record.get('config') or {})})"
    else:
        held = "other files (no synth record)"
    raise ConfigError(
        f"holds {held}; writing {describe(wanted)} here would mix two datasets: choose a new "
        "or empty folder, or pass --overwrite to replace it",
        path=out,
    )


def _scene_job(config: SynthConfig, job: tuple[int, int]) -> tuple[str, str]:
    return scene_text(config, *job)


def write_dataset(
    out: Path, config: SynthConfig, progress: Callable[[int], None] | None = None, *,
    overwrite: bool = False, workers: int = 1,
) -> SynthSummary:  # fmt: skip
    """Write the maps and every split; ``progress(n)`` after each batch of ``n`` scenes. A
    folder that holds other data is refused unless ``overwrite`` (:func:`claim_output`); the
    same synth again writes nothing (the summary says ``unchanged``). ``workers`` processes
    generate the scenes; the files are the same bytes for any number."""
    out = Path(out)
    existing = claim_output(out, config, overwrite=overwrite)
    if existing is not None:
        return existing
    cities = city_maps(config)
    maps = {name: write_map(city, out / "map_files") for name, city in cities.items()}
    counts = config.split_counts()
    ids = sequence_ids(config)
    per_city = dict.fromkeys(cities, 0)
    jobs: list[tuple[int, int]] = []
    folders: list[Path] = []
    for split in SPLITS:
        data = out / split / "data"
        data.mkdir(parents=True, exist_ok=True)
        steps = config.obs_steps if split.startswith("test") else config.steps
        jobs += [(len(jobs) + k, steps) for k in range(counts[split])]
        folders += [data] * counts[split]
    rows, pending = 0, 0
    scenes = ordered_map(partial(_scene_job, config), jobs, workers)
    for (index, _), data, (city, text) in zip(jobs, folders, scenes, strict=True):
        (data / f"{ids[index]}.csv").write_text(text, encoding="ascii", newline="\n")
        per_city[city] += 1
        rows += text.count("\n") - 1
        pending += 1
        if progress is not None and pending >= 16:
            progress(pending)
            pending = 0
    if progress is not None and pending:
        progress(pending)
    summary = SynthSummary(
        out=out,
        map_files=maps,
        lanes_per_city={name: city.n_lanes for name, city in cities.items()},
        scenes_per_split=counts,
        scenes_per_city=per_city,
        rows=rows,
    )
    tmp = out / f".{SYNTH_RECORD}.tmp-{os.getpid()}"
    tmp.write_text(json.dumps(synth_record(config, summary), indent=1, sort_keys=True) + "\n")
    os.replace(tmp, out / SYNTH_RECORD)  # last: the record marks a complete synth
    return summary
