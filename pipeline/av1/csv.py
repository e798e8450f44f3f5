"""Argoverse 1 forecasting CSV → validated :class:`RawSequence` (polars, declared schema).

The fast path parses the file once with the schema of ``schemas/av1_csv.json`` and validates in
numpy. Only a file that fails to parse is read again as text, to name the offending row and field.
Row numbers in messages are 1-based file lines (the header is line 1).
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
import polars as pl

from ftgn.errors import CsvFormatError, SequenceError
from ftgn.pipeline.config import SceneConfig
from ftgn.pipeline.records import AgentKind, RawSequence
from ftgn.pipeline.tracks import first_appearance_codes, group_rows, missing_frames
from ftgn.schemas import load_schema

_SCHEMA = load_schema("av1_csv")
COLUMNS: tuple[str, ...] = tuple(c["name"] for c in _SCHEMA["columns"])
_DTYPES = {"Float64": pl.Float64, "String": pl.String}
POLARS_SCHEMA = {c["name"]: _DTYPES[c["dtype"]] for c in _SCHEMA["columns"]}
OBJECT_TYPES: dict[str, int] = dict(_SCHEMA["object_type_codes"])
MAX_CSV_BYTES = 50_000_000
"""Largest CSV read; an Argoverse 1 sequence is ~100-300 KB, so a bigger file is not one."""


def read_csv_bytes(data: bytes, path: str | Path) -> pl.DataFrame:
    """Parse the table with the declared schema; typed errors for encoding, header and cells."""
    if not data.strip():
        raise CsvFormatError(f"empty file; expected the header {','.join(COLUMNS)}", path=path)
    try:
        data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data[: exc.start].count(b"\n") + 1
        raise CsvFormatError(
            f"not valid UTF-8 (byte 0x{data[exc.start]:02x} at offset {exc.start}); "
            "expected a UTF-8 CSV",
            path=path,
            row=line,
        ) from None
    header_line = data.split(b"\n", 1)[0].decode().strip().lstrip("\ufeff")
    header = [h.strip() for h in header_line.split(",")]
    if header != list(COLUMNS):
        missing = [c for c in COLUMNS if c not in header]
        extra = [c for c in header if c not in COLUMNS]
        detail = []
        if missing:
            detail.append(f"missing columns {missing}")
        if extra:
            detail.append(f"unexpected columns {extra}")
        if not detail:
            detail.append(f"columns out of order {header}")
        raise CsvFormatError(
            f"{'; '.join(detail)}; expected the header {','.join(COLUMNS)}", path=path, row=1
        )
    try:
        df = pl.read_csv(io.BytesIO(data), schema=POLARS_SCHEMA, has_header=True)
    except (pl.exceptions.ComputeError, pl.exceptions.PolarsError) as exc:
        _locate_parse_error(data, path, exc)
        raise AssertionError("unreachable") from exc  # _locate_parse_error always raises
    if df.height == 0:
        raise CsvFormatError("header only; expected at least one data row", path=path, row=2)
    return df


def _locate_parse_error(data: bytes, path: str | Path, exc: Exception) -> None:
    """Re-read as text to find the first cell that is not of its column's type."""
    try:
        text = pl.read_csv(
            io.BytesIO(data), schema=dict.fromkeys(COLUMNS, pl.String), has_header=True
        )
    except pl.exceptions.PolarsError as exc2:
        raise CsvFormatError(f"malformed CSV ({str(exc2).splitlines()[0]})", path=path) from None
    for name, dtype in POLARS_SCHEMA.items():
        if dtype == pl.String:
            continue
        col = text[name]
        parsed = col.str.strip_chars().cast(pl.Float64, strict=False)
        bad = (parsed.is_null() & col.is_not_null()) | col.is_null()
        if bad.any():
            i = int(bad.arg_max())  # type: ignore[arg-type]
            raise CsvFormatError(
                f"value {col[i]!r} is not a number; expected a float",
                path=path,
                row=i + 2,
                field=name,
            )
    raise CsvFormatError(f"malformed CSV ({str(exc).splitlines()[0]})", path=path)


def frame_indices(
    timestamps_s: np.ndarray, expected_steps: int, config: SceneConfig, path: str | Path
) -> tuple[np.ndarray, np.ndarray]:
    """Map raw timestamps to frame indices on the 10 Hz grid, tolerating jitter.

    Returns ``(frame per row, relative time of each frame)``.
    """
    uniq, inverse = np.unique(timestamps_s, return_inverse=True)
    if uniq.shape[0] != expected_steps:
        raise SequenceError(
            f"{uniq.shape[0]} distinct timestamps; expected {expected_steps} for this split",
            path=path,
            field="TIMESTAMP",
        )
    rel = uniq - uniq[0]
    grid = np.rint(rel * config.frame_rate_hz)
    off = np.abs(rel - grid * config.frame_period_s)
    worst = int(np.argmax(off))
    if off[worst] > config.timestamp_jitter_s or not np.array_equal(grid, np.arange(grid.shape[0])):
        step = np.diff(rel)
        k = int(np.argmax(np.abs(step - config.frame_period_s))) if step.size else 0
        raise SequenceError(
            f"timestamps are not {config.frame_rate_hz:g} Hz: step {k} → {k + 1} is "
            f"{step[k] if step.size else 0:.4f} s; expected {config.frame_period_s:g} s "
            f"± {config.timestamp_jitter_s:g} s",
            path=path,
            field="TIMESTAMP",
        )
    return inverse.astype(np.int16), rel


def parse_sequence(
    df: pl.DataFrame, path: str | Path, split: str, config: SceneConfig
) -> RawSequence:
    """Validate the semantics of one sequence table and group its rows into ordered tracks."""
    cfg = config.for_split(split)
    expected_steps = cfg.total_steps
    x = df["X"].to_numpy()
    y = df["Y"].to_numpy()
    ts = df["TIMESTAMP"].to_numpy()
    for name, col in (("TIMESTAMP", ts), ("X", x), ("Y", y)):
        bad = ~np.isfinite(col)
        if bad.any():
            i = int(np.argmax(bad))
            raise CsvFormatError(
                f"value {float(col[i])!r} is not finite; expected a finite float",
                path=path, row=i + 2, field=name,
            )  # fmt: skip
    # String columns as numpy object arrays: elementwise numpy beats per-call polars overhead on
    # tables of a few hundred rows.
    text = {name: df[name].to_numpy() for name in ("TRACK_ID", "OBJECT_TYPE", "CITY_NAME")}
    for name, col in text.items():
        nulls = np.equal(col, None)
        if nulls.any():
            i = int(np.argmax(nulls))
            raise CsvFormatError("empty value; expected a string", path=path, row=i + 2, field=name)
    back = np.diff(ts) < 0
    if back.any():
        i = int(np.argmax(back)) + 1
        raise SequenceError(
            f"rows are not sorted by TIMESTAMP ({float(ts[i])!r} after {float(ts[i - 1])!r}); "
            "expected time-sorted rows",
            path=path, row=i + 2, field="TIMESTAMP",
        )  # fmt: skip

    cities = sorted(set(text["CITY_NAME"].tolist()))
    if len(cities) != 1 or cities[0] not in cfg.cities:
        raise SequenceError(
            f"city {cities}; expected one of {list(cfg.cities)}",
            path=path, field="CITY_NAME",
        )  # fmt: skip
    city = str(cities[0])

    obj = text["OBJECT_TYPE"]
    kind = np.full(obj.shape[0], -1, np.int8)
    for name, code_value in OBJECT_TYPES.items():
        kind[obj == name] = code_value
    if (kind < 0).any():
        i = int(np.argmax(kind < 0))
        raise SequenceError(
            f"unknown object type {obj[i]!r}; expected one of {list(OBJECT_TYPES)}",
            path=path, row=i + 2, field="OBJECT_TYPE",
        )  # fmt: skip

    frame, rel_time = frame_indices(ts, expected_steps, cfg, path)

    ids = text["TRACK_ID"]
    code, seen, first_row = first_appearance_codes(ids)
    uniq_ids = np.array(list(seen), dtype=object)
    track_kind = kind[first_row]
    mixed = kind != track_kind[code]
    if mixed.any():
        i = int(np.argmax(mixed))
        raise SequenceError(
            f"track {ids[i]!r} changes OBJECT_TYPE; expected one type per track",
            path=path, row=i + 2, field="OBJECT_TYPE",
        )  # fmt: skip
    for kcode, name in ((AgentKind.AGENT, "AGENT"), (AgentKind.AV, "AV")):
        n = int((track_kind == kcode).sum())
        if n != 1:
            raise SequenceError(
                f"{n} {name} tracks; expected exactly one", path=path, field="OBJECT_TYPE"
            )
    # Order: AGENT, AV, then OTHERS by first appearance.
    order = np.lexsort((first_row, np.minimum(track_kind, 2)))
    grouped = group_rows(code, order, frame)
    if grouped.duplicate_row is not None:
        i = grouped.duplicate_row
        raise SequenceError(
            f"duplicate row for track {ids[i]!r} at TIMESTAMP {float(ts[i])!r}; "
            "expected one row per (TRACK_ID, TIMESTAMP)",
            path=path, row=i + 2, field="TRACK_ID",
        )  # fmt: skip
    if grouped.frames_of(0).shape[0] != expected_steps:
        missing = missing_frames(grouped.frames_of(0), expected_steps)
        raise SequenceError(
            f"AGENT has no row at step(s) {missing[:5].tolist()}; expected a row at each of the "
            f"{expected_steps} steps",
            path=path, field="TRACK_ID",
        )  # fmt: skip
    if not (grouped.frames_of(1) < cfg.obs_steps).any():
        raise SequenceError(
            f"AV has no row in the {cfg.obs_steps} observed steps; expected at least one",
            path=path, field="TRACK_ID",
        )  # fmt: skip
    rows = grouped.rows
    return RawSequence(
        sequence_id=Path(path).stem,
        city=city,
        start_timestamp_s=float(ts.min()),
        frame_time_s=rel_time,
        track_ids=tuple(str(s) for s in uniq_ids[order]),
        track_kind=track_kind[order].astype(np.int8),
        track_offsets=grouped.offsets,
        frame=grouped.frame.astype(np.int16),
        city_xy=np.stack([x[rows], y[rows]], axis=1),
    )


def read_sequence(path: str | Path, split: str, config: SceneConfig) -> RawSequence:
    """Read and validate one AV1 CSV. ``split`` decides the expected step count."""
    p = Path(path)
    try:
        size = p.stat().st_size
        if size > MAX_CSV_BYTES:  # refuse before reading: a huge file must not exhaust memory
            raise CsvFormatError(
                f"file is {size / 1e6:.1f} MB; expected an Argoverse sequence of at most "
                f"{MAX_CSV_BYTES / 1e6:.0f} MB",
                path=p,
            )
        data = p.read_bytes()
    except OSError as exc:
        raise CsvFormatError(f"cannot read file ({exc.strerror})", path=p) from None
    return parse_sequence(read_csv_bytes(data, p), p, split, config)
