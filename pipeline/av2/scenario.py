"""Argoverse 2 scenario parquet (``scenario_<id>.parquet``) → validated :class:`RawSequence`.

Columns and their type families come from ``schemas/av2_scenario.json``; only the required
columns are read. A scenario's timestamps are ``linspace(start_timestamp, end_timestamp,
num_timestamps)`` (ns), as the release defines them. The checks every format ends with are shared
with AV1 (:mod:`ftgn.pipeline.tracks`).

Row numbers in messages (the rule of both formats): table rows count from 1 in file order, the
first row is row 1 (``pyarrow`` index 0).

Track order (deterministic): the focal track (AGENT), the ego track ``"AV"`` (AV), then every
other track (OTHERS) by first appearance: ascending first timestep, ties broken by the position
of the track's first row in the file. Each track keeps its AV2 ``object_type`` and
``object_category`` as :class:`ObjectType` / :class:`TrackCategory` codes.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from ftgn.errors import ScenarioFormatError, SequenceError
from ftgn.pipeline.config import SceneConfig
from ftgn.pipeline.records import AgentKind, ObjectType, RawSequence, TrackCategory
from ftgn.pipeline.tracks import (
    SequenceRows,
    TableWords,
    TrackCodes,
    encode,
    first_true_row,
    raw_sequence,
)
from ftgn.schemas import load_schema

_SCHEMA = load_schema("av2_scenario")
REQUIRED: tuple[str, ...] = tuple(c["name"] for c in _SCHEMA["columns"] if c["required"])
KINDS: dict[str, str] = {c["name"]: c["kind"] for c in _SCHEMA["columns"]}
AV_TRACK_ID: str = _SCHEMA["av_track_id"]
SCENARIO_FILE = re.compile(r"^scenario_(?P<id>.+)\.parquet$")
OBJECT_TYPES: dict[str, int] = {t.name.lower(): int(t) for t in ObjectType}
NS_PER_S = 1e9

_KIND_TEST = {
    "bool": pa.types.is_boolean,
    "int": pa.types.is_integer,
    "float": pa.types.is_floating,
    "string": lambda t: pa.types.is_string(t) or pa.types.is_large_string(t),
}
_KIND_WORD = {"bool": "a boolean", "int": "an integer", "float": "a float", "string": "a string"}


def _type_ok(kind: str, dtype: pa.DataType) -> bool:
    if pa.types.is_dictionary(dtype):  # pandas categoricals round-trip as dictionaries
        dtype = dtype.value_type
    return bool(_KIND_TEST[kind](dtype))


def _column(table: pa.Table, name: str) -> np.ndarray:
    col = table.column(name)
    if pa.types.is_dictionary(col.type):
        col = pc.cast(col, col.type.value_type)
    out: np.ndarray = col.to_numpy()
    kind = KINDS[name]
    if kind == "int":
        return out.astype(np.int64)
    if kind == "float":
        return out.astype(np.float64)
    return out


def read_scenario_table(path: str | Path) -> dict[str, np.ndarray]:
    """The required columns of one scenario file as numpy arrays; typed errors for unreadable
    files, missing columns, wrong types and nulls."""
    p = Path(path)
    expected = f"expected an Argoverse 2 scenario parquet with columns {list(REQUIRED)}"
    try:
        pf = pq.ParquetFile(p)
        schema = pf.schema_arrow
    except FileNotFoundError:
        raise ScenarioFormatError("file not found", path=p) from None
    except (OSError, pa.ArrowException) as exc:
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise ScenarioFormatError(
            f"not a readable parquet file ({first}); {expected}", path=p
        ) from None
    missing = [c for c in REQUIRED if c not in schema.names]
    if missing:
        raise ScenarioFormatError(
            f"missing columns {missing}; {expected}", path=p, field=missing[0]
        )
    for name in REQUIRED:
        dtype = schema.field(name).type
        if not _type_ok(KINDS[name], dtype):
            raise ScenarioFormatError(
                f"column type {dtype}; expected {_KIND_WORD[KINDS[name]]} column",
                path=p, field=name,
            )  # fmt: skip
    try:
        table = pf.read(columns=list(REQUIRED))
    except (OSError, pa.ArrowException) as exc:
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise ScenarioFormatError(f"truncated or corrupt parquet ({first})", path=p) from None
    if table.num_rows == 0:
        raise ScenarioFormatError("no rows; expected one row per (track, timestep)", path=p)
    for name in REQUIRED:
        col = table.column(name)
        if col.null_count:
            row = first_true_row(col.is_null().to_numpy(zero_copy_only=False))
            raise ScenarioFormatError(
                f"null value; expected {_KIND_WORD[KINDS[name]]}", path=p, row=row, field=name
            )
    return {name: _column(table, name) for name in REQUIRED}


def _constant(cols: dict[str, np.ndarray], name: str, path: Path) -> Any:
    """The one value a scenario-level column repeats on every row."""
    col = cols[name]
    differs = col != col[0]
    if differs.any():
        row = first_true_row(differs)
        raise SequenceError(
            f"value {col[row - 1]!r} differs from row 1's {col[0]!r}; expected one value per "
            "scenario",
            path=path, row=row, field=name,
        )  # fmt: skip
    return col[0]


def _frame_times(
    cols: dict[str, np.ndarray], expected_steps: int, test: bool, cfg: SceneConfig, path: Path
) -> tuple[float, np.ndarray]:
    """(start time in s, (expected_steps,) relative time of each frame in s)."""
    start_ns = float(_constant(cols, "start_timestamp", path))
    end_ns = float(_constant(cols, "end_timestamp", path))
    n = int(_constant(cols, "num_timestamps", path))
    if n < expected_steps or (n != expected_steps and not test):
        raise SequenceError(
            f"num_timestamps {n}; expected {expected_steps} for this split",
            path=path, field="num_timestamps",
        )  # fmt: skip
    if not (np.isfinite(start_ns) and np.isfinite(end_ns)):
        raise SequenceError(
            f"timestamps {start_ns!r} .. {end_ns!r}; expected finite values (ns)",
            path=path, field="start_timestamp",
        )  # fmt: skip
    span_s = (end_ns - start_ns) / NS_PER_S
    want_s = (n - 1) * cfg.frame_period_s
    if abs(span_s - want_s) > cfg.timestamp_jitter_s:
        raise SequenceError(
            f"{n} timestamps span {span_s:.4f} s; expected {want_s:g} s ± "
            f"{cfg.timestamp_jitter_s:g} s ({cfg.frame_rate_hz:g} Hz)",
            path=path, field="end_timestamp",
        )  # fmt: skip
    return start_ns / NS_PER_S, np.linspace(0.0, span_s, n)[:expected_steps]


def parse_scenario(
    cols: dict[str, np.ndarray], path: str | Path, split: str, config: SceneConfig
) -> RawSequence:
    """Validate the semantics of one scenario table and group its rows into ordered tracks."""
    p = Path(path)
    cfg = config.for_split(split)
    expected_steps, obs = cfg.total_steps, cfg.obs_steps
    scenario_id = str(_constant(cols, "scenario_id", p))
    m = SCENARIO_FILE.match(p.name)
    if m and m.group("id") != scenario_id:
        raise SequenceError(
            f"scenario_id {scenario_id!r}; expected {m.group('id')!r} from the file name",
            path=p, field="scenario_id",
        )  # fmt: skip
    city = str(_constant(cols, "city", p))
    if city not in cfg.cities:
        raise SequenceError(
            f"city {city!r}; expected one of {list(cfg.cities)}", path=p, field="city"
        )
    focal = str(_constant(cols, "focal_track_id", p))
    start_s, frame_time_s = _frame_times(cols, expected_steps, split.startswith("test"), cfg, p)

    x, y = cols["position_x"], cols["position_y"]
    for name, col in (("position_x", x), ("position_y", y)):
        bad = ~np.isfinite(col)
        if bad.any():
            row = first_true_row(bad)
            raise ScenarioFormatError(
                f"value {float(col[row - 1])!r} is not finite; expected a finite float (m)",
                path=p, row=row, field=name,
            )  # fmt: skip
    step = cols["timestep"]
    bad = (step < 0) | (step >= expected_steps)
    if bad.any():
        row = first_true_row(bad)
        raise SequenceError(
            f"timestep {int(step[row - 1])}; expected 0..{expected_steps - 1} for this split",
            path=p, row=row, field="timestep",
        )  # fmt: skip
    bad = cols["observed"].astype(bool) != (step < obs)
    if bad.any():
        row = first_true_row(bad)
        raise SequenceError(
            f"observed={bool(cols['observed'][row - 1])} at timestep {int(step[row - 1])}; "
            f"expected observed exactly at timesteps 0..{obs - 1} (obs_steps {obs})",
            path=p, row=row, field="observed",
        )  # fmt: skip
    words = _words(focal)
    type_code = encode(cols["object_type"], OBJECT_TYPES, "object_type", "object_type", words, p)
    category = cols["object_category"]
    bad = ~np.isin(category, [int(c) for c in TrackCategory])
    if bad.any():
        row = first_true_row(bad)
        raise SequenceError(
            f"unknown object_category {int(category[row - 1])}; expected one of "
            f"{ {c.name: int(c) for c in TrackCategory} }",
            path=p, row=row, field="object_category",
        )  # fmt: skip

    tracks = TrackCodes.of(cols["track_id"])
    track_type = tracks.per_track(type_code, "object_type", words, p)
    track_category = tracks.per_track(category, "object_category", words, p).astype(np.int8)
    if focal not in tracks.index:
        raise SequenceError(
            f"focal track {focal!r} has no rows; expected focal_track_id to name a track",
            path=p, field="focal_track_id",
        )  # fmt: skip
    if focal == AV_TRACK_ID or AV_TRACK_ID not in tracks.index:
        why = "is the focal track" if focal == AV_TRACK_ID else "has no rows"
        raise SequenceError(
            f"track {AV_TRACK_ID!r} {why}; expected the ego vehicle's own track",
            path=p, field="track_id",
        )  # fmt: skip
    kind = np.full(len(tracks), AgentKind.OTHERS, np.int8)
    kind[tracks.index[focal]] = AgentKind.AGENT
    kind[tracks.index[AV_TRACK_ID]] = AgentKind.AV
    rows = SequenceRows(
        sequence_id=scenario_id,
        city=city,
        start_timestamp_s=start_s,
        frame_time_s=frame_time_s,
        tracks=tracks,
        track_kind=kind,
        frame=step,
        time_value=step,
        city_xy=np.stack([x, y], axis=1),
        track_object_type=track_type,
        track_category=track_category,
    )
    return raw_sequence(rows, obs, words, p)


def _words(focal: str) -> TableWords:
    return TableWords(
        agent=f"focal track {focal!r}", agent_field="focal_track_id", av=f"track {AV_TRACK_ID!r}",
        av_field="track_id", track_field="track_id", time_field="timestep", step="timestep",
    )  # fmt: skip


def read_scenario(path: str | Path, split: str, config: SceneConfig) -> RawSequence:
    """Read and validate one AV2 scenario. ``split`` decides the expected step count."""
    return parse_scenario(read_scenario_table(path), path, split, config)
