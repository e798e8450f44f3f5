"""The AV1 CSV reader: the tiny fixtures, the real too-short sample, and a table of bad inputs."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from ftgn.errors import CsvFormatError, InputError, SequenceError
from ftgn.pipeline.av1.csv import COLUMNS
from ftgn.pipeline.av1.sequence import read_sequence
from ftgn.pipeline.config import AV1_CITIES, AV1_FUTURE_STEPS, AV1_OBS_STEPS, SceneConfig
from ftgn.pipeline.records import AgentKind, RawSequence
from ftgn.schemas import load_schema

GOOD = Path(__file__).parent / "data" / "av1_tiny" / "train" / "data" / "101.csv"


def test_schema_file_drives_columns() -> None:
    assert [c["name"] for c in load_schema("av1_csv")["columns"]] == list(COLUMNS)


def test_schema_file_documents_the_format_constants() -> None:
    schema = load_schema("av1_csv")
    total = AV1_OBS_STEPS + AV1_FUTURE_STEPS
    assert schema["steps_per_split"] == {"train": total, "val": total, "test": AV1_OBS_STEPS}
    city = next(c for c in schema["columns"] if c["name"] == "CITY_NAME")
    assert tuple(city["enum"]) == AV1_CITIES


def test_reads_tiny_sequence(scene_config: SceneConfig) -> None:
    raw = read_sequence(GOOD, "train", scene_config)
    assert raw.sequence_id == "101"
    assert raw.city == "MIA"
    assert raw.frame_time_s.shape == (50,)
    assert raw.frame_time_s[0] == 0.0
    assert np.allclose(np.diff(raw.frame_time_s), 0.1, atol=0.01)
    assert raw.track_kind.tolist()[:2] == [AgentKind.AGENT, AgentKind.AV]
    # AGENT first, AV second, then OTHERS by first appearance (the step-3 one before step 4).
    assert raw.track_ids[2].endswith("555") and raw.track_ids[3].endswith("733")
    counts = np.diff(raw.track_offsets)
    assert counts.tolist() == [50, 50, 1, 27, 2]
    for k in range(len(raw.track_ids)):
        f = raw.frame[raw.track_offsets[k] : raw.track_offsets[k + 1]]
        assert np.all(np.diff(f) > 0)


def test_test_split_has_20_steps(tiny_root: Path, scene_config: SceneConfig) -> None:
    raw = read_sequence(tiny_root / "test_obs" / "data" / "201.csv", "test", scene_config)
    assert raw.frame_time_s.shape == (20,)
    with pytest.raises(SequenceError, match="expected 50"):
        read_sequence(tiny_root / "test_obs" / "data" / "201.csv", "val", scene_config)


def test_real_too_short_file_rejected(shared_data: Path, scene_config: SceneConfig) -> None:
    path = shared_data / "av1" / "too_short_0.csv"
    with pytest.raises(SequenceError) as info:
        read_sequence(path, "train", scene_config)
    msg = str(info.value)
    assert "too_short_0.csv" in msg and "2 distinct timestamps" in msg and "expected 50" in msg


def _lines() -> list[str]:
    return GOOD.read_text().splitlines()


def _replace_cell(row: int, col: str, value: str) -> str:
    """101.csv with one cell replaced (``row``: 1-based file line, i.e. data row ``row - 1``)."""
    lines = _lines()
    cells = lines[row - 1].split(",")
    cells[COLUMNS.index(col)] = value
    lines[row - 1] = ",".join(cells)
    return "\n".join(lines) + "\n"


def _drop_rows(pred: Callable[[str], bool]) -> str:
    lines = _lines()
    return "\n".join([lines[0]] + [ln for ln in lines[1:] if not pred(ln)]) + "\n"


def _agent_type(new: str) -> str:
    return "\n".join(ln.replace(",AGENT,", f",{new},") for ln in _lines()) + "\n"


def _second_agent() -> str:
    return "\n".join(ln.replace("733,OTHERS", "733,AGENT") for ln in _lines()) + "\n"


def _timestamps(fn: Callable[[float], float]) -> str:
    lines = _lines()
    out = [lines[0]]
    for ln in lines[1:]:
        cells = ln.split(",")
        cells[0] = repr(fn(float(cells[0])))
        out.append(",".join(cells))
    return "\n".join(out) + "\n"


_first_ts = float(_lines()[1].split(",")[0])

BAD_CASES = [
    ("empty", b"", CsvFormatError, "empty file", None, None),
    ("header_only", (",".join(COLUMNS) + "\n").encode(), CsvFormatError, "header only, no row 1 (line 2)", 1, None),
    ("missing_column", "\n".join(ln.rsplit(",", 1)[0] for ln in _lines()).encode(),
     CsvFormatError, "missing columns ['CITY_NAME'] (line 1)", 0, None),
    ("extra_column", "\n".join(ln + ",1" for ln in _lines()).encode(),
     CsvFormatError, "unexpected columns", 0, None),
    ("non_numeric", _replace_cell(7, "X", "abc").encode(), CsvFormatError, "'abc' is not a number (line 7)", 6, "X"),
    ("nan", _replace_cell(5, "Y", "nan").encode(), CsvFormatError, "not finite (line 5)", 4, "Y"),
    ("inf", _replace_cell(9, "X", "inf").encode(), CsvFormatError, "not finite (line 9)", 8, "X"),
    ("no_agent", _agent_type("OTHERS").encode(), SequenceError, "0 AGENT tracks", None, "OBJECT_TYPE"),
    ("two_agents", _second_agent().encode(), SequenceError, "2 AGENT tracks", None, "OBJECT_TYPE"),
    ("no_av", _drop_rows(lambda ln: ",AV," in ln).encode(), SequenceError, "0 AV tracks", None, None),
    ("unknown_type", _replace_cell(3, "OBJECT_TYPE", "BUS").encode(), SequenceError, "unknown object type 'BUS' (line 3)", 2, "OBJECT_TYPE"),
    ("agent_gap", _drop_rows(lambda ln: ",AGENT," in ln and ln.startswith(_lines()[40].split(",")[0])).encode(),
     SequenceError, "AGENT has no row at step", None, None),
    ("unknown_city", "\n".join(ln.replace(",MIA", ",NYC") for ln in _lines()).encode(),
     SequenceError, "city ['NYC']; expected one of", None, "CITY_NAME"),
    ("duplicate", ("\n".join([*_lines()[:5], _lines()[4], *_lines()[5:]]) + "\n").encode(),
     SequenceError, "duplicate row", 5, "TRACK_ID"),
    ("unsorted", ("\n".join([_lines()[0], *_lines()[5:9], *_lines()[1:5], *_lines()[9:]]) + "\n").encode(),
     SequenceError, "not sorted by TIMESTAMP", None, "TIMESTAMP"),
    ("not_10hz", _timestamps(lambda t: _first_ts + (t - _first_ts) * 1.5).encode(),
     SequenceError, "not 10 Hz", None, "TIMESTAMP"),
    ("non_utf8", GOOD.read_bytes()[:200] + b"\xff\xfe" + GOOD.read_bytes()[200:], CsvFormatError, "not valid UTF-8 (byte 0xff at offset 200) (line 3)", 2, None),
]  # fmt: skip


@pytest.mark.parametrize(
    ("data", "error", "text", "row", "field"),
    [case[1:] for case in BAD_CASES],
    ids=[case[0] for case in BAD_CASES],
)
def test_bad_input_table(
    tmp_path: Path,
    scene_config: SceneConfig,
    data: bytes,
    error: type[InputError],
    text: str,
    row: int | None,
    field: str | None,
) -> None:
    path = tmp_path / "42.csv"
    path.write_bytes(data)
    with pytest.raises(error) as info:
        read_sequence(path, "train", scene_config)
    exc = info.value
    assert text in str(exc)
    assert exc.path == str(path) and str(path) in str(exc)
    if row is not None:
        assert exc.row == row
    if field is not None:
        assert exc.field == field
    assert "expected" in str(exc)


# What pandas (argoverse-api's reader) accepts, read as the clean file is: the same sequence.
def _quoted(line: str) -> str:
    return ",".join(f'"{c}"' for c in line.split(","))


LENIENT_CASES = [
    ("blank_last_line", GOOD.read_bytes() + b"\n"),
    ("blank_lines_inside", ("\n".join([*_lines()[:4], "", "  ", *_lines()[4:]]) + "\n").encode()),
    ("blank_first_line", b"\n" + GOOD.read_bytes()),
    ("crlf", GOOD.read_bytes().replace(b"\n", b"\r\n")),
    ("crlf_blank_last_line", GOOD.read_bytes().replace(b"\n", b"\r\n") + b"\r\n"),
    ("utf8_bom", b"\xef\xbb\xbf" + GOOD.read_bytes()),
    ("quoted_fields", ("\n".join(_quoted(ln) for ln in _lines()) + "\n").encode()),
    ("no_final_newline", GOOD.read_bytes().rstrip(b"\n")),
    ("space_after_number", _replace_cell(3, "X", _lines()[3 - 1].split(",")[3] + " ").encode()),
]  # fmt: skip


def _same_sequence(a: RawSequence, b: RawSequence) -> bool:
    from dataclasses import fields

    for f in fields(a):
        x, y = getattr(a, f.name), getattr(b, f.name)
        same = np.array_equal(x, y) if isinstance(x, np.ndarray) else x == y
        if not same:
            return False
    return True


@pytest.mark.parametrize("data", [c[1] for c in LENIENT_CASES], ids=[c[0] for c in LENIENT_CASES])
def test_reads_what_pandas_reads(tmp_path: Path, scene_config: SceneConfig, data: bytes) -> None:
    path = tmp_path / "101.csv"
    path.write_bytes(data)
    assert _same_sequence(
        read_sequence(path, "train", scene_config), read_sequence(GOOD, "train", scene_config)
    )


@pytest.mark.parametrize("data", [c[1] for c in LENIENT_CASES], ids=[c[0] for c in LENIENT_CASES])
def test_fast_and_exact_parsers_read_the_same_table(data: bytes) -> None:
    """pyarrow's fast parse and the polars parse (the one that names faults) give the same
    columns and string codes wherever both accept a table."""
    from ftgn.pipeline.av1.csv import _parse_arrow, _parse_polars, _prepare

    clean, words = _prepare(data, "x.csv")
    fast, exact = _parse_arrow(clean, words), _parse_polars(clean, words, "x.csv")
    assert fast is not None
    for name in ("timestamp", "x", "y"):
        assert np.array_equal(getattr(fast, name), getattr(exact, name))
    assert fast.strings.keys() == exact.strings.keys()
    for name, (code, values) in fast.strings.items():
        assert np.array_equal(code, exact.strings[name][0]) and values == exact.strings[name][1]


def test_fast_parser_declines_what_it_cannot_name() -> None:
    """An empty cell or a short row makes the fast parse decline, so the polars path names it."""
    from ftgn.pipeline.av1.csv import _parse_arrow, _prepare

    for bad in (_replace_cell(6, "X", ""), _replace_cell(6, "TRACK_ID", "")):
        assert _parse_arrow(*_prepare(bad.encode(), "x.csv")) is None
    assert _parse_arrow(*_prepare(_truncate_last_row(3), "x.csv")) is None


def _truncate_last_row(fields: int) -> bytes:
    lines = _lines()
    lines[-1] = ",".join(lines[-1].split(",")[:fields])
    return ("\n".join(lines) + "\n").encode()


def _blank_lines_after(line: int, text: str) -> bytes:
    lines = text.splitlines()
    return ("\n".join([*lines[:line], "", "", *lines[line:]]) + "\n").encode()


_last_row = len(_lines()) - 1
REFUSED_CASES = [
    ("truncated_last_row", _truncate_last_row(3), f"row {_last_row}: 3 of 6 fields (line {_last_row + 1}); expected 6", _last_row, None),
    ("truncated_then_blank", _truncate_last_row(3) + b"\n\n", f"row {_last_row}: 3 of 6 fields (line {_last_row + 1})", _last_row, None),
    ("long_row", _replace_cell(4, "CITY_NAME", "MIA,7").encode(), "row 3: 7 of 6 fields (line 4)", 3, None),
    ("empty_x", _replace_cell(6, "X", "").encode(), "empty value (line 6); expected a float", 5, "X"),
    # With blank lines skipped, rows count as pandas counts them and the line is the file's.
    ("bad_cell_after_blank_lines", _blank_lines_after(3, _replace_cell(7, "X", "abc")), "'abc' is not a number (line 9)", 6, "X"),
]  # fmt: skip


@pytest.mark.parametrize(
    ("data", "text", "row", "field"),
    [c[1:] for c in REFUSED_CASES],
    ids=[c[0] for c in REFUSED_CASES],
)
def test_refusal_names_the_real_cause(
    tmp_path: Path, scene_config: SceneConfig, data: bytes, text: str, row: int, field: str | None
) -> None:
    path = tmp_path / "42.csv"
    path.write_bytes(data)
    with pytest.raises(CsvFormatError) as info:
        read_sequence(path, "train", scene_config)
    assert text in str(info.value) and "nan" not in str(info.value)
    assert info.value.row == row and info.value.field == field
