"""Argoverse 1 forecasting CSV → validated :class:`RawSequence` (polars, declared schema).

The fast path parses the file once with the schema of ``schemas/av1_csv.json`` and validates in
numpy. Only a file that fails to parse is read again as text, to name the offending row and field.
The checks every format ends with (tracks, duplicates, the AGENT at every step, the AV observed)
are shared with AV2 (:mod:`ftgn.pipeline.tracks`).

Row numbers in messages (the rule of both formats): data rows count from 1, the header is row 0;
each message adds the file line, "(line N + 1)" for row N.
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
import polars as pl

from ftgn.errors import CsvFormatError, SequenceError
from ftgn.pipeline.config import SceneConfig
from ftgn.pipeline.records import AgentKind, RawSequence
from ftgn.pipeline.tracks import (
    SequenceRows,
    TableWords,
    TrackCodes,
    data_row,
    encode,
    first_true_row,
    raw_sequence,
)
from ftgn.schemas import load_schema

_SCHEMA = load_schema("av1_csv")
COLUMNS: tuple[str, ...] = tuple(c["name"] for c in _SCHEMA["columns"])
_DTYPES = {"Float64": pl.Float64, "String": pl.String}
POLARS_SCHEMA = {c["name"]: _DTYPES[c["dtype"]] for c in _SCHEMA["columns"]}
OBJECT_TYPES: dict[str, int] = dict(_SCHEMA["object_type_codes"])
MAX_CSV_BYTES = 50_000_000
"""Largest CSV read; an Argoverse 1 sequence is ~100-300 KB, so a bigger file is not one."""
HEADER_ROW = 0
"""The row number of the header (file line 1); data row N is file line N + 1."""
WORDS = TableWords(
    agent="AGENT", agent_field="TRACK_ID", av="AV", av_field="TRACK_ID", track_field="TRACK_ID",
    time_field="TIMESTAMP", step="step", first_line=2,
)  # fmt: skip
_line = WORDS.line  # ' (line N)' for a row number


def read_csv_bytes(data: bytes, path: str | Path) -> pl.DataFrame:
    """Parse the table with the declared schema; typed errors for encoding, header and cells."""
    if not data.strip():
        raise CsvFormatError(f"empty file; expected the header {','.join(COLUMNS)}", path=path)
    try:
        data.decode("utf-8")
    except UnicodeDecodeError as exc:
        row = data[: exc.start].count(b"\n")  # the header (row 0) is line 1
        raise CsvFormatError(
            f"not valid UTF-8 (byte 0x{data[exc.start]:02x} at offset {exc.start}){_line(row)}; "
            "expected a UTF-8 CSV",
            path=path,
            row=row,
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
            f"{'; '.join(detail)}{_line(HEADER_ROW)}; expected the header {','.join(COLUMNS)}",
            path=path,
            row=HEADER_ROW,
        )
    try:
        df = pl.read_csv(io.BytesIO(data), schema=POLARS_SCHEMA, has_header=True)
    except (pl.exceptions.ComputeError, pl.exceptions.PolarsError) as exc:
        _locate_parse_error(data, path, exc)
        raise AssertionError("unreachable") from exc  # _locate_parse_error always raises
    if df.height == 0:
        raise CsvFormatError(
            f"header only, no row 1{_line(1)}; expected at least one data row", path=path, row=1
        )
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
            row = data_row(int(bad.arg_max() or 0))
            raise CsvFormatError(
                f"value {col[row - 1]!r} is not a number{_line(row)}; expected a float",
                path=path,
                row=row,
                field=name,
            )
    raise CsvFormatError(f"malformed CSV ({str(exc).splitlines()[0]})", path=path)


def frame_indices(
    timestamps_s: np.ndarray, expected_steps: int, config: SceneConfig, path: str | Path
) -> tuple[np.ndarray, np.ndarray]:
    """Map raw timestamps to frame indices on the ``config.frame_rate_hz`` grid, tolerating jitter.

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
    p = Path(path)
    cfg = config.for_split(split)
    x = df["X"].to_numpy()
    y = df["Y"].to_numpy()
    ts = df["TIMESTAMP"].to_numpy()
    for name, col in (("TIMESTAMP", ts), ("X", x), ("Y", y)):
        bad = ~np.isfinite(col)
        if bad.any():
            row = first_true_row(bad)
            raise CsvFormatError(
                f"value {float(col[row - 1])!r} is not finite{_line(row)}; expected a finite float",
                path=p, row=row, field=name,
            )  # fmt: skip
    # String columns as numpy object arrays: elementwise numpy beats per-call polars overhead on
    # tables of a few hundred rows.
    text = {name: df[name].to_numpy() for name in ("TRACK_ID", "OBJECT_TYPE", "CITY_NAME")}
    for name, col in text.items():
        nulls = np.equal(col, None)  # type: ignore[call-overload]  # no stub for object arrays
        if nulls.any():
            row = first_true_row(nulls)
            raise CsvFormatError(
                f"empty value{_line(row)}; expected a string", path=p, row=row, field=name
            )
    back = np.diff(ts) < 0
    if back.any():
        row = first_true_row(back) + 1  # the later of the two rows
        raise SequenceError(
            f"rows are not sorted by TIMESTAMP ({float(ts[row - 1])!r} after "
            f"{float(ts[row - 2])!r}){_line(row)}; expected time-sorted rows",
            path=p, row=row, field="TIMESTAMP",
        )  # fmt: skip

    cities = sorted(set(text["CITY_NAME"].tolist()))
    if len(cities) != 1 or cities[0] not in cfg.cities:
        raise SequenceError(
            f"city {cities}; expected one of {list(cfg.cities)}",
            path=p, field="CITY_NAME",
        )  # fmt: skip

    kind = encode(text["OBJECT_TYPE"], OBJECT_TYPES, "object type", "OBJECT_TYPE", WORDS, p)
    frame, rel_time = frame_indices(ts, cfg.total_steps, cfg, p)
    tracks = TrackCodes.of(text["TRACK_ID"])
    track_kind = tracks.per_track(kind, "OBJECT_TYPE", WORDS, p)
    for kcode in (AgentKind.AGENT, AgentKind.AV):
        n = int((track_kind == kcode).sum())
        if n != 1:
            raise SequenceError(
                f"{n} {kcode.name} tracks; expected exactly one", path=p, field="OBJECT_TYPE"
            )
    rows = SequenceRows(
        sequence_id=p.stem,
        city=str(cities[0]),
        start_timestamp_s=float(ts.min()),
        frame_time_s=rel_time,
        tracks=tracks,
        track_kind=track_kind,
        frame=frame,
        time_value=ts,
        city_xy=np.stack([x, y], axis=1),
    )
    return raw_sequence(rows, cfg.obs_steps, WORDS, p)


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
