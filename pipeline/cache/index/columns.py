"""The scene index: one parquet row per scene of a version or view (and per quarantined input).

Columns, their dtypes and the definitions of "turns" and "stops" are data:
``schemas/derived/scene_index_v1.json``, which this module and the tests read. Everything in a row
is derived from the shard (counts, AGENT motion) or from the build's inputs (source file and
hash), so the index is not part of a version id; the manifest records its sha256, and ``verify``
recomputes every derived column from the shards.

The per-scene values are pure numpy over a shard's flat columns, one pass per shard and no
per-scene Python loop. :func:`shard_scene_values` is the definition ``stats`` and ``inspect`` have
always used; :func:`agent_motion` adds the heading change and the final speed.
"""

from __future__ import annotations

import hashlib
import io
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import polars as pl

from ftgn.errors import CacheError
from ftgn.pipeline.cache.read.shard_sources import ranges
from ftgn.pipeline.cache.store.backends import Store
from ftgn.pipeline.cache.store.shard_layout import CITY_NAMES, untext
from ftgn.pipeline.records import F64
from ftgn.schemas.derived import load_derived_schema

INDEX_SCHEMA = load_derived_schema("scene_index_v1")
INDEX_VERSION: int = INDEX_SCHEMA["version"]
INDEX_FILE: str = INDEX_SCHEMA["file"]
_DTYPES: dict[str, type[pl.DataType]] = {
    "String": pl.String, "Int32": pl.Int32, "Float64": pl.Float64, "Boolean": pl.Boolean,
}  # fmt: skip
COLUMNS: dict[str, type[pl.DataType]] = {
    name: _DTYPES[spec["dtype"]] for name, spec in INDEX_SCHEMA["columns"].items()
}
"""Column → polars dtype, in file order."""
DEFINITIONS: dict[str, float] = {k: v["value"] for k, v in INDEX_SCHEMA["definitions"].items()}
"""The thresholds below by name; a view's id hashes them with :data:`INDEX_VERSION`."""
HEADING_WINDOW_STEPS = int(DEFINITIONS["heading_window_steps"])
"""W: a heading is the direction of the AGENT's displacement over W steps (0.5 s at 10 Hz)."""
MIN_HEADING_DISPLACEMENT_M = float(DEFINITIONS["min_heading_displacement_m"])
"""A W-step displacement shorter than this has no heading (the AGENT stands or creeps)."""
TURN_THRESHOLD_DEG = float(DEFINITIONS["turn_threshold_deg"])
"""``agent_turns``: the heading changes by at least this much between the last observed moving
window and the last moving window of the ground-truth future."""
STOP_SPEED_MPS = float(DEFINITIONS["stop_speed_mps"])
"""``agent_stops``: the AGENT's speed over the last W future steps is below this."""
DERIVED = [c for c in COLUMNS if c not in ("source_file", "source_sha256")]
"""The columns that a shard alone determines (what ``verify`` recomputes)."""
NEEDED = (
    "scene_id", "city", "scene_num_agents", "scene_num_lanes", "frame_num_edges",
    "agent_num_points", "lane_num_points", "agent_xy", "agent_frame", "obs_time_s", "future_xy",
)  # fmt: skip
"""The shard arrays the index is computed from."""


def _offsets(counts: np.ndarray) -> np.ndarray:
    return np.concatenate([[0], np.cumsum(counts.astype(np.int64))]).astype(np.int64)


def shard_scene_values(c: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Per-scene values of one shard: counts, AGENT speed (m/s) and future displacement (m)."""
    n_agents = c["scene_num_agents"].astype(np.int64)
    n_lanes = c["scene_num_lanes"].astype(np.int64)
    s = n_agents.shape[0]
    agent_scene = np.repeat(np.arange(s), n_agents)
    lane_scene = np.repeat(np.arange(s), n_lanes)
    a_vec = c["agent_num_points"].astype(np.float64) - 1
    l_vec = c["lane_num_points"].astype(np.float64) - 1
    vectors = np.bincount(agent_scene, a_vec, s) + np.bincount(lane_scene, l_vec, s)
    # The AGENT is each scene's first agent; its last two observed points give the speed.
    a_start = np.concatenate([[0], np.cumsum(n_agents)])
    p_end = np.concatenate([[0], np.cumsum(c["agent_num_points"].astype(np.int64))])
    has = n_agents > 0
    last = p_end[a_start[:-1][has] + 1] - 1
    xy, frame, t_s = c["agent_xy"].astype(np.float64), c["agent_frame"], c["obs_time_s"]
    rows = np.flatnonzero(has)
    dt = t_s[rows, frame[last]].astype(np.float64) - t_s[rows, frame[last - 1]]
    dist = np.linalg.norm(xy[last] - xy[last - 1], axis=1)
    speed = np.full(s, np.nan)
    speed[rows] = np.where(dt > 0, dist / np.where(dt > 0, dt, 1.0), np.nan)
    fut = c["future_xy"]
    disp = np.linalg.norm(fut[:, -1].astype(np.float64), axis=1) if fut.shape[1] else np.zeros(0)
    return {
        "agents": n_agents, "lanes": n_lanes, "vectors": vectors.astype(np.int64),
        "edges": c["frame_num_edges"].astype(np.int64).sum(axis=1), "agent_speed_mps": speed,
        "future_displacement_m": disp,
    }  # fmt: skip


def last_heading_rad(path_xy: F64, window: int = HEADING_WINDOW_STEPS) -> F64:
    """(S,) direction of the last ``window``-step displacement of at least
    :data:`MIN_HEADING_DISPLACEMENT_M` along each (S, T, 2) path (NaN points never count); NaN
    where there is none."""
    s, t = path_xy.shape[:2]
    out = np.full(s, np.nan)
    if t < 2:
        return out
    w = min(window, t - 1)
    d = path_xy[:, w:] - path_xy[:, :-w]
    with np.errstate(invalid="ignore"):
        moved = np.hypot(d[..., 0], d[..., 1]) >= MIN_HEADING_DISPLACEMENT_M
    rows = np.flatnonzero(moved.any(axis=1))
    last = (t - w - 1) - np.argmax(moved[rows, ::-1], axis=1)
    step = d[rows, last]
    out[rows] = np.arctan2(step[:, 1], step[:, 0])
    return out


def agent_motion(c: dict[str, np.ndarray], dt_s: float) -> dict[str, np.ndarray]:
    """Per-scene AGENT heading change (deg, left positive, in (-180, 180]) from the observed steps
    to the ground-truth future, and its speed over the last W future steps (m/s); NaN for test
    splits and where a heading is undefined."""
    n_agents = c["scene_num_agents"].astype(np.int64)
    s, obs = n_agents.shape[0], c["obs_time_s"].shape[1]
    future = c["future_xy"].astype(np.float64)
    nan = np.full(s, np.nan)
    if future.shape[1] < 2:
        return {"agent_heading_change_deg": nan, "agent_final_speed_mps": nan.copy()}
    a_first = _offsets(n_agents)[:-1][n_agents > 0]
    p_off = _offsets(c["agent_num_points"])
    first, end = p_off[a_first], p_off[a_first + 1]
    points = ranges(first, end)
    observed = np.full((s, obs, 2), np.nan)
    scene = np.repeat(np.flatnonzero(n_agents > 0), end - first)
    observed[scene, c["agent_frame"][points].astype(np.int64)] = c["agent_xy"][points]
    return {
        "agent_heading_change_deg": heading_change_deg(observed, future),
        "agent_final_speed_mps": final_speed_mps(future, dt_s),
    }


def heading_change_deg(observed: F64, future: F64) -> F64:
    """(S,) signed heading change (deg, left positive, in (-180, 180]) from the last heading of
    each (S, T_obs, 2) observed path (NaN where unobserved) to the last heading of its
    (S, T, 2) future: ``agent_heading_change_deg``'s definition, for any future (a prediction's
    too)."""
    turn = last_heading_rad(future) - last_heading_rad(observed)
    change: F64 = np.degrees(np.pi - np.mod(np.pi - turn, 2 * np.pi))
    return change


def final_speed_mps(future: F64, dt_s: float) -> F64:
    """(S,) speed over the last W steps of each (S, T >= 2, 2) future path (m/s):
    ``agent_final_speed_mps``'s definition."""
    w = min(HEADING_WINDOW_STEPS, future.shape[1] - 1)
    speed: F64 = np.linalg.norm(future[:, -1] - future[:, -1 - w], axis=1) / (w * dt_s)
    return speed


def _column(values: np.ndarray | list[Any], dtype: type[pl.DataType], name: str) -> pl.Series:
    if isinstance(values, np.ndarray) and values.dtype.kind == "f":
        return pl.Series(name, values, dtype=dtype, nan_to_null=True)
    return pl.Series(name, values, dtype=dtype)


def scene_rows(
    c: dict[str, np.ndarray], *, split: str, shard: int, dt_s: float,
    source_files: Sequence[str | None] | None = None, hashes: Mapping[str, str] | None = None,
) -> pl.DataFrame:  # fmt: skip
    """The index rows of one shard's scenes (``c``: its decoded :data:`NEEDED` columns, or those
    of a view's selected rows), ``row`` = position in the shard."""
    ids = untext(c["scene_id"])
    n = len(ids)
    files = list(source_files) if source_files is not None else [None] * n
    if len(files) != n:
        raise CacheError(f"{len(files)} source files for {n} scenes of shard {shard} of {split}")
    values, motion = shard_scene_values(c), agent_motion(c, dt_s)
    change = motion["agent_heading_change_deg"]
    has_future = c["future_xy"].shape[1] > 0
    with np.errstate(invalid="ignore"):
        turns = np.abs(change) >= TURN_THRESHOLD_DEG  # NaN: False
        stops = motion["agent_final_speed_mps"] < STOP_SPEED_MPS
    data: dict[str, Any] = {
        "split": [split] * n, "shard": np.full(n, shard), "row": np.arange(n), "scene_id": ids,
        "source_file": files,
        "source_sha256": [None if f is None or hashes is None else hashes.get(f) for f in files],
        "city": [CITY_NAMES.get(int(x), str(int(x))) for x in c["city"]],
        "num_agents": values["agents"], "num_lanes": values["lanes"],
        "num_vectors": values["vectors"], "num_edges": values["edges"],
        "agent_speed_mps": values["agent_speed_mps"], "agent_heading_change_deg": change,
        "agent_final_speed_mps": motion["agent_final_speed_mps"],
        "future_displacement_m": values["future_displacement_m"] if has_future else [None] * n,
        "agent_turns": turns.tolist() if has_future else [None] * n,
        "agent_stops": stops.tolist() if has_future else [None] * n,
        "quarantined": [False] * n, "quarantine_kind": [None] * n,
    }  # fmt: skip
    return pl.DataFrame([_column(data[k], t, k) for k, t in COLUMNS.items()])


def quarantine_rows(
    split: str, entries: Sequence[Mapping[str, str]], hashes: Mapping[str, str] | None = None
) -> pl.DataFrame:
    """One index row per quarantined input of ``split`` (``entries``: the manifest's), by file."""
    rows = sorted((e["file"], e["kind"]) for e in entries if e["split"] == split)
    table: dict[str, list[Any]] = {k: [None] * len(rows) for k in COLUMNS}
    table["split"] = [split] * len(rows)
    table["source_file"] = [f for f, _ in rows]
    table["source_sha256"] = [None if hashes is None else hashes.get(f) for f, _ in rows]
    table["quarantined"] = [True] * len(rows)
    table["quarantine_kind"] = [k for _, k in rows]
    return pl.DataFrame([pl.Series(k, table[k], dtype=t) for k, t in COLUMNS.items()])


def empty_index() -> pl.DataFrame:
    return pl.DataFrame(schema=COLUMNS)


def concat(parts: Sequence[pl.DataFrame]) -> pl.DataFrame:
    """Index parts in order (an empty index for none)."""
    return pl.concat(list(parts), how="vertical") if parts else empty_index()


# --------------------------------------------------------------------------- file and manifest


def index_bytes(table: pl.DataFrame) -> bytes:
    """The parquet file of an index (zstd, column statistics for predicate pushdown)."""
    buf = io.BytesIO()
    table.select(list(COLUMNS)).write_parquet(buf, compression="zstd", statistics=True)
    return buf.getvalue()


def index_entry(blob: bytes, rows: int) -> dict[str, Any]:
    """The manifest's ``index`` entry for the file ``blob``."""
    return {"path": INDEX_FILE, "sha256": hashlib.sha256(blob).hexdigest(), "rows": rows,
            "schema_version": INDEX_VERSION, "definitions": DEFINITIONS}  # fmt: skip


def parse_index(blob: bytes, where: str) -> pl.DataFrame:
    """An index file's table; a :class:`CacheError` for an unreadable file or foreign columns."""
    try:
        table = pl.read_parquet(io.BytesIO(blob))
    except Exception as exc:  # polars and arrow raise several types for damaged files
        reason = f"unreadable scene index ({type(exc).__name__}: {exc})"
        raise CacheError(reason, path=where) from None
    got = {k: str(v) for k, v in table.schema.items()}
    want = {k: str(v()) for k, v in COLUMNS.items()}
    if got != want:
        raise CacheError(
            f"scene index columns {got} differ from schemas/derived/scene_index_v1.json's {want}",
            path=where,
        )
    return table


def read_index(version: Store, manifest: Mapping[str, Any]) -> pl.DataFrame | None:
    """The index the manifest lists, checked against its sha256 (None when it lists none)."""
    entry = manifest.get("index")
    if entry is None:
        return None
    where = version.where(INDEX_FILE)
    if not isinstance(entry, dict) or entry.get("path") != INDEX_FILE:
        raise CacheError(f"manifest 'index' is not {{path: {INDEX_FILE!r}, sha256, rows, ...}}",
                         path=version.where("manifest.json"), field="index")  # fmt: skip
    if entry.get("schema_version") != INDEX_VERSION:
        raise CacheError(f"scene index schema version {entry.get('schema_version')!r}; this ftgn "
                         f"reads {INDEX_VERSION} (run `ftgn-prep index --cache` to rebuild it)",
                         path=where)  # fmt: skip
    if entry.get("definitions") != DEFINITIONS:
        raise CacheError(f"scene index made with definitions {entry.get('definitions')}, not "
                         f"{DEFINITIONS} (run `ftgn-prep index --cache` to rebuild it)",
                         path=where)  # fmt: skip
    try:
        blob = version.read_bytes(INDEX_FILE)
    except FileNotFoundError:
        raise CacheError("scene index missing (the manifest lists one); run `ftgn-prep index "
                         "--cache` to rebuild it", path=where) from None  # fmt: skip
    if hashlib.sha256(blob).hexdigest() != entry.get("sha256"):
        raise CacheError("scene index checksum mismatch (content changed or truncated); run "
                         "`ftgn-prep index --cache` to rebuild it", path=where)  # fmt: skip
    table = parse_index(blob, where)
    if table.height != entry.get("rows"):
        raise CacheError(f"scene index has {table.height} rows; the manifest says "
                         f"{entry.get('rows')}", path=where)  # fmt: skip
    return table


def scenes_of(table: pl.DataFrame, split: str | None = None) -> pl.DataFrame:
    """The scene rows (not the quarantined inputs) of ``table``, of one split if given."""
    rows = table.filter(~pl.col("quarantined"))
    return rows if split is None else rows.filter(pl.col("split") == split)


def row_problems(label: str, got: pl.DataFrame, want: pl.DataFrame) -> list[str]:
    """One line if ``got`` (index rows) differs from ``want`` (recomputed) in a derived column."""
    if got.height != want.height:
        return [f"{label}: the index lists {got.height} scenes; the shard holds {want.height}"]
    for name in DERIVED:
        a, b = got[name], want[name]
        same = (a == b) | (a.is_null() & b.is_null())
        bad = (~same.fill_null(False)).arg_true()
        if bad.len():
            i = int(bad[0])
            return [f"{label}: index column {name!r} disagrees with the shard in {bad.len()} "
                    f"rows (first: row {i}, scene {want['scene_id'][i]!r}: {a[i]!r} vs "
                    f"{b[i]!r})"]  # fmt: skip
    return []
