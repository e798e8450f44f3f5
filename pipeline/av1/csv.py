"""Argoverse 1 forecasting CSV → validated :class:`RawSequence` (polars, declared schema).

The fast path parses the file once with the schema of ``schemas/av1_csv.json`` and validates in
numpy. Only a file that fails to parse is read again as text, to name the offending row and field.
The checks every format ends with (tracks, duplicates, the AGENT at every step, the AV observed)
are shared with AV2 (:mod:`ftgn.pipeline.tracks`).

Row numbers in messages (the rule of both formats): data rows count from 1, the header is row 0;
each message adds the file line, "(line N + 1)" for row N.
"""

from __future__ import annotations

import csv
import io
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import polars as pl
import pyarrow as pa
import pyarrow.csv as pa_csv

from ftgn.errors import CsvFormatError
from ftgn.pipeline.records import F64, I64
from ftgn.pipeline.tracks import (
    TableWords,
    data_row,
    dictionary_array_codes,
    dictionary_codes,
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


@dataclass(frozen=True, eq=False)
class CsvTable:
    """A parsed sequence table: numbers as numpy, each string column coded by first appearance,
    and the words its messages use (file lines of its rows). No cell is empty."""

    timestamp: F64
    x: F64
    y: F64
    strings: dict[str, tuple[I64, list[str]]]
    """Column → ((R,) code of each row, the value of each code), for TRACK_ID, OBJECT_TYPE and
    CITY_NAME."""
    words: TableWords


_BOM = b"\xef\xbb\xbf"
_LINE_START_SPACE = np.zeros(256, bool)
_LINE_START_SPACE[list(b" \t\n\r\x0b\x0c")] = True
"""Bytes that may start a blank line: a file where no line starts with one has none."""


def _skip_blank_lines(data: bytes) -> tuple[bytes, tuple[int, ...] | None]:
    """Drop blank (whitespace-only) lines, as pandas' ``skip_blank_lines`` does.

    Returns the table without them and the file line of each data row, or ``None`` where no line
    was dropped (rows are then lines 2, 3, ...).
    """
    # One vectorized look at the first byte of every line (bytes.__contains__ of "\n\n" and the
    # like cost ~90 us each on a 70 KB file, since "\n" recurs every line).
    b = np.frombuffer(data, np.uint8)
    starts = np.flatnonzero(b[:-1] == 0x0A) + 1
    if not (_LINE_START_SPACE[b[:1]].any() or _LINE_START_SPACE[b[starts]].any()):
        return data, None
    kept = [(i + 1, ln) for i, ln in enumerate(data.split(b"\n")) if ln.strip()]
    lines = tuple(i for i, _ in kept[1:])
    clean = b"\n".join(ln for _, ln in kept) + b"\n"
    return clean, None if lines == tuple(range(2, len(kept) + 1)) else lines


def _words(row_lines: tuple[int, ...] | None) -> TableWords:
    return WORDS if row_lines is None else replace(WORDS, row_lines=row_lines)


def read_csv_bytes(data: bytes, path: str | Path) -> CsvTable:
    """Parse the table with the declared schema; typed errors for encoding, header and cells.

    Accepts what pandas (argoverse-api's reader) accepts: a UTF-8 BOM, CRLF line ends, blank
    lines and quoted fields. A short or long row is refused by its field count.
    """
    data, words = _prepare(data, path)
    return _parse_arrow(data, words) or _parse_polars(data, words, path)


def _prepare(data: bytes, path: str | Path) -> tuple[bytes, TableWords]:
    """Encoding, BOM, blank lines and the header: the table both parsers then read."""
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
    if data.startswith(_BOM):
        data = data[len(_BOM) :]
    if not data.strip():
        raise CsvFormatError(f"empty file; expected the header {','.join(COLUMNS)}", path=path)
    data, row_lines = _skip_blank_lines(data)
    words = _words(row_lines)
    header_line = data.split(b"\n", 1)[0].decode().strip()
    header = [h.strip() for h in next(csv.reader([header_line]))]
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
    return data, words


def _parse_polars(data: bytes, words: TableWords, path: str | Path) -> CsvTable:
    """The exact parse, for a table the fast one declined: it names the row and field at fault
    (the same table as :func:`_parse_arrow` where both accept one)."""
    try:
        df = pl.read_csv(io.BytesIO(data), schema=POLARS_SCHEMA, has_header=True)
    except (pl.exceptions.ComputeError, pl.exceptions.PolarsError) as exc:
        _check_field_counts(data, words, path)
        df = _reparse_as_text(data, words, path, exc)
    if df.height == 0:
        raise CsvFormatError(
            f"header only, no row 1{words.line(1)}; expected at least one data row",
            path=path,
            row=1,
        )
    if any(col.null_count() for col in df.iter_columns()):
        _check_field_counts(data, words, path)
        _locate_empty_cell(df, words, path)
    return CsvTable(
        timestamp=df["TIMESTAMP"].to_numpy(),
        x=df["X"].to_numpy(),
        y=df["Y"].to_numpy(),
        strings={name: dictionary_codes(df[name].to_arrow()) for name in _STRING_COLUMNS},
        words=words,
    )


_STRING_COLUMNS = tuple(n for n in COLUMNS if POLARS_SCHEMA[n] == pl.String)
_ARROW_CONVERT = pa_csv.ConvertOptions(
    column_types={
        n: pa.float64() if t == pl.Float64 else pa.dictionary(pa.int32(), pa.string())
        for n, t in POLARS_SCHEMA.items()
    },
    null_values=[""],
    strings_can_be_null=True,
    check_utf8=False,  # decoded above
)


def _parse_arrow(data: bytes, words: TableWords) -> CsvTable | None:
    """The fast parse of a well-formed table (pyarrow's CSV reader, one thread, strings
    dictionary-coded while parsing); ``None`` for anything else (a bad cell, an empty one, a
    short row), which the polars path then reads again to name the fault."""
    try:
        table = pa_csv.read_csv(
            pa.py_buffer(data),
            read_options=pa_csv.ReadOptions(
                use_threads=False, block_size=len(data) + 1, column_names=COLUMNS, skip_rows=1
            ),
            convert_options=_ARROW_CONVERT,
        )
    except (pa.ArrowInvalid, pa.ArrowTypeError):
        return None
    if table.num_rows == 0 or any(c.null_count or c.num_chunks != 1 for c in table.columns):
        return None
    numbers = {n: _float_column(table.column(n).chunk(0)) for n in ("TIMESTAMP", "X", "Y")}
    return CsvTable(
        timestamp=numbers["TIMESTAMP"],
        x=numbers["X"],
        y=numbers["Y"],
        strings={n: dictionary_array_codes(table.column(n).chunk(0)) for n in _STRING_COLUMNS},
        words=words,
    )


def _float_column(array: pa.Array) -> F64:
    """A null-free float64 Arrow array as numpy, without pyarrow's per-call ``to_numpy`` cost."""
    return np.frombuffer(array.buffers()[1], np.float64, len(array), array.offset * 8)


def _check_field_counts(data: bytes, words: TableWords, path: str | Path) -> None:
    """Refuse the first data row whose field count is not the header's (pandas fills a short row
    with NaN, which would then be reported as a value; the cause is the row)."""
    rows = csv.reader(io.StringIO(data.decode("utf-8")))
    next(rows)
    for index, fields in enumerate(rows):
        if len(fields) != len(COLUMNS):
            row = data_row(index)
            raise CsvFormatError(
                f"{len(fields)} of {len(COLUMNS)} fields{words.line(row)}; "
                f"expected {len(COLUMNS)} comma-separated fields ({','.join(COLUMNS)})",
                path=path,
                row=row,
            )


def _locate_empty_cell(df: pl.DataFrame, words: TableWords, path: str | Path) -> None:
    """Name the first empty cell (a row of the right length with a field left out)."""
    empty = df.select(pl.any_horizontal(pl.all().is_null())).to_series()
    index = int(empty.arg_max() or 0)
    name = next(c for c in COLUMNS if df[c][index] is None)
    kind = "a float" if POLARS_SCHEMA[name] == pl.Float64 else "a string"
    row = data_row(index)
    raise CsvFormatError(
        f"empty value{words.line(row)}; expected {kind}", path=path, row=row, field=name
    )


def _reparse_as_text(
    data: bytes, words: TableWords, path: str | Path, exc: Exception
) -> pl.DataFrame:
    """Re-read as text: the table where every number only has spaces around it (pandas and
    pyarrow read ``1.5 `` as 1.5; polars' parser refuses it), else the first cell that is not
    of its column's type."""
    try:
        text = pl.read_csv(
            io.BytesIO(data), schema=dict.fromkeys(COLUMNS, pl.String), has_header=True
        )
    except pl.exceptions.PolarsError as exc2:
        raise CsvFormatError(f"malformed CSV ({str(exc2).splitlines()[0]})", path=path) from None
    numbers = {}
    for name, dtype in POLARS_SCHEMA.items():
        if dtype == pl.String:
            continue
        col = text[name]
        parsed = numbers[name] = col.str.strip_chars().cast(pl.Float64, strict=False)
        bad = (parsed.is_null() & col.is_not_null()) | col.is_null()
        if bad.any():
            row = data_row(int(bad.arg_max() or 0))
            raise CsvFormatError(
                f"value {col[row - 1]!r} is not a number{words.line(row)}; expected a float",
                path=path,
                row=row,
                field=name,
            )
    if text.height and all(c.null_count() == 0 for c in numbers.values()):
        return text.with_columns(**numbers)
    raise CsvFormatError(f"malformed CSV ({str(exc).splitlines()[0]})", path=path)
