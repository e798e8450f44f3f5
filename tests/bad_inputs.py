"""The bad-input corpus of ``test_reliability_inputs.py``: the good files, and one broken file
(or map) per case with the exact reason build-cache must quarantine it for.

The good files are the tiny fixture plus a twin of ``101.csv`` in PIT (whose map is the MIA map
under PIT's name), so that a broken map of one city can be shown to leave the other city alone:

    train/data/100.csv (MIA), 300.csv (MIA), 500.csv (PIT)

Each case adds one broken file (``train/data/200.csv``, sorted between good ones, or a broken map).
"""

from __future__ import annotations

import re
import shutil
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import pytest

from ftgn.pipeline.av1.csv import COLUMNS, MAX_CSV_BYTES

TINY = Path(__file__).parent / "data" / "av1_tiny"
TOO_SHORT = Path(__file__).parents[2] / "shared" / "data" / "av1" / "too_short_0.csv"
MIA_MAP = "pruned_argoverse_MIA_10316_vector_map.xml"
PIT_MAP = "pruned_argoverse_PIT_10314_vector_map.xml"
BAD = "train/data/200.csv"
PIT_FILE = "train/data/500.csv"
HEADER = ",".join(COLUMNS)


# --------------------------------------------------------------------------- the good files


def good_lines() -> list[str]:
    return (TINY / "train" / "data" / "101.csv").read_text().splitlines()


def write_good(raw: Path, exclude: frozenset[str] = frozenset()) -> None:
    maps = raw / "map_files"
    maps.mkdir(parents=True)
    shutil.copy(TINY / "map_files" / MIA_MAP, maps / MIA_MAP)
    shutil.copy(TINY / "map_files" / MIA_MAP, maps / PIT_MAP)  # the same roads, named PIT
    files = {
        "train/data/100.csv": (TINY / "train" / "data" / "101.csv").read_text(),
        "train/data/300.csv": (TINY / "train" / "data" / "102.csv").read_text(),
        PIT_FILE: "\n".join(good_lines()).replace(",MIA", ",PIT") + "\n",
    }
    for rel, text in files.items():
        if rel not in exclude:
            (raw / rel).parent.mkdir(parents=True, exist_ok=True)
            (raw / rel).write_text(text)


# --------------------------------------------------------------------------- the corpus


def csv_text(lines: list[str]) -> str:
    return "\n".join(lines) + "\n"


def with_cell(row: int, column: str, value: str) -> str:
    """101.csv with one cell replaced (``row``: 1-based file line, i.e. data row ``row - 1``)."""
    lines = good_lines()
    cells = lines[row - 1].split(",")
    cells[COLUMNS.index(column)] = value
    lines[row - 1] = ",".join(cells)
    return csv_text(lines)


def mapped(fn: Callable[[list[str]], list[str]]) -> str:
    """101.csv with every line's cells transformed by ``fn``."""
    return csv_text([",".join(fn(line.split(","))) for line in good_lines()])


def drop_column(name: str) -> str:
    i = COLUMNS.index(name)
    return mapped(lambda c: c[:i] + c[i + 1 :])


def retype(old: str, new: str, track: str | None = None) -> str:
    def fn(c: list[str]) -> list[str]:
        if c[2] == old and (track is None or c[1].endswith(track)):
            c[2] = new
        return c

    return mapped(fn)


def drop_rows(pred: Callable[[int, list[str]], bool]) -> str:
    """101.csv without the data rows where ``pred(step of the AGENT row count, cells)`` holds."""
    lines = good_lines()
    stamps = sorted({float(ln.split(",")[0]) for ln in lines[1:]})
    keep = [lines[0]]
    for ln in lines[1:]:
        cells = ln.split(",")
        if not pred(stamps.index(float(cells[0])), cells):
            keep.append(ln)
    return csv_text(keep)


def swap_rows(a: int, b: int) -> str:
    lines = good_lines()
    lines[a - 1], lines[b - 1] = lines[b - 1], lines[a - 1]
    return csv_text(lines)


def duplicate_row(row: int) -> str:
    lines = good_lines()
    return csv_text([*lines[:row], lines[row - 1], *lines[row:]])


def retime(fn: Callable[[int, float], float]) -> str:
    """101.csv with each timestamp t of step k replaced by ``fn(k, t)``."""
    lines = good_lines()
    stamps = sorted({float(ln.split(",")[0]) for ln in lines[1:]})

    def cell(c: list[str]) -> list[str]:
        if c[0] != "TIMESTAMP":
            t = float(c[0])
            c[0] = repr(fn(stamps.index(t), t))
        return c

    return mapped(cell)


def shifted(dx_m: float) -> str:
    return mapped(
        lambda c: c if c[0] == "TIMESTAMP" else [*c[:3], f"{float(c[3]) + dx_m:.4f}", *c[4:]]
    )


def non_utf8() -> bytes:
    data = bytearray(csv_text(good_lines()).encode())
    lines = data.split(b"\n")
    offset = sum(len(ln) + 1 for ln in lines[:5]) + 3  # inside file line 6
    data[offset] = 0xFF
    return bytes(data)


@dataclass(frozen=True)
class Case:
    id: str
    damage: Callable[[Path], None]
    """Breaks the copy of the good files at the given raw root."""
    kind: str | None
    """The quarantine kind (error class), or None when the file must build."""
    reason: str = ""
    """Regex of the whole reason after the path of ``blamed``."""
    blamed: str = BAD
    """The file (relative to the raw root) whose path starts the reason."""
    quarantined: tuple[str, ...] = (BAD,)

    def __repr__(self) -> str:
        return self.id


def bad_file(content: str | bytes) -> Callable[[Path], None]:
    def damage(raw: Path) -> None:
        data = content.encode() if isinstance(content, str) else content
        (raw / BAD).write_bytes(data)

    return damage


def copy_in(source: Path, rel: str) -> Callable[[Path], None]:
    def damage(raw: Path) -> None:
        if not source.is_file():
            pytest.skip(f"{source} not found (see shared/data/README.md)")
        shutil.copy(source, raw / rel)

    return damage


def oversized(raw: Path) -> None:
    with open(raw / BAD, "wb") as fh:  # sparse: 200 MB on paper, nothing on the disk
        fh.write((HEADER + "\n").encode())
        fh.truncate(200_000_000)


def edit_map(fn: Callable[[str], str]) -> Callable[[Path], None]:
    def damage(raw: Path) -> None:
        path = raw / "map_files" / PIT_MAP
        path.write_text(fn(path.read_text()))

    return damage


def truncate_map(text: str) -> str:
    return text[: len(text) // 2]


def dangling_node(text: str) -> str:
    return text.replace('<nd ref="0" />', '<nd ref="999999" />', 1)


def drop_pit_map(raw: Path) -> None:
    (raw / "map_files" / PIT_MAP).unlink()


MAP = f"map_files/{PIT_MAP}"
E = re.escape
CASES = [
    Case("empty-file", bad_file(""), "CsvFormatError", E(f": empty file; expected the header {HEADER}")),
    Case("header-only", bad_file(HEADER + "\n"), "CsvFormatError", E(", row 1: header only, no row 1 (line 2); expected at least one data row")),
    Case("missing-column", bad_file(drop_column("Y")), "CsvFormatError", E(f", row 0: missing columns ['Y'] (line 1); expected the header {HEADER}")),
    Case("wrong-column", bad_file(csv_text([HEADER.replace(",X,", ",LON,"), *good_lines()[1:]])), "CsvFormatError",
         E(f", row 0: missing columns ['X']; unexpected columns ['LON'] (line 1); expected the header {HEADER}")),
    Case("extra-column", bad_file(mapped(lambda c: [*c, "SPEED" if c[0] == "TIMESTAMP" else "1.0"])), "CsvFormatError",
         E(f", row 0: unexpected columns ['SPEED'] (line 1); expected the header {HEADER}")),
    Case("reordered-columns", bad_file(mapped(lambda c: [*c[:3], c[4], c[3], c[5]])), "CsvFormatError",
         E(", row 0: columns out of order ['TIMESTAMP', 'TRACK_ID', 'OBJECT_TYPE', 'Y', 'X', 'CITY_NAME'] (line 1); expected the header ") + ".*"),
    Case("non-numeric-x", bad_file(with_cell(7, "X", "abc")), "CsvFormatError", E(", row 6, field 'X': value 'abc' is not a number (line 7); expected a float")),
    Case("non-numeric-timestamp", bad_file(with_cell(3, "TIMESTAMP", "12:00")), "CsvFormatError", E(", row 2, field 'TIMESTAMP': value '12:00' is not a number (line 3); expected a float")),
    Case("nan-y", bad_file(with_cell(9, "Y", "NaN")), "CsvFormatError", E(", row 8, field 'Y': value nan is not finite (line 9); expected a finite float")),
    Case("inf-x", bad_file(with_cell(5, "X", "inf")), "CsvFormatError", E(", row 4, field 'X': value inf is not finite (line 5); expected a finite float")),
    Case("minus-inf-timestamp", bad_file(with_cell(4, "TIMESTAMP", "-inf")), "CsvFormatError", E(", row 3, field 'TIMESTAMP': value -inf is not finite (line 4); expected a finite float")),
    Case("empty-track-id", bad_file(with_cell(4, "TRACK_ID", "")), "CsvFormatError", E(", row 3, field 'TRACK_ID': empty value (line 4); expected a string")),
    Case("no-agent", bad_file(retype("AGENT", "OTHERS")), "SequenceError", E(", field 'OBJECT_TYPE': 0 AGENT tracks; expected exactly one")),
    Case("two-agents", bad_file(retype("OTHERS", "AGENT", track="733")), "SequenceError", E(", field 'OBJECT_TYPE': 2 AGENT tracks; expected exactly one")),
    Case("no-av", bad_file(retype("AV", "OTHERS")), "SequenceError", E(", field 'OBJECT_TYPE': 0 AV tracks; expected exactly one")),
    Case("unknown-object-type", bad_file(with_cell(10, "OBJECT_TYPE", "BUS")), "SequenceError",
         E(", row 9, field 'OBJECT_TYPE': unknown object type 'BUS' (line 10); expected one of ['AGENT', 'AV', 'OTHERS']")),
    Case("av-not-observed", bad_file(drop_rows(lambda k, c: c[2] == "AV" and k < 20)), "SequenceError",
         E(", field 'TRACK_ID': AV has no row in the 20 observed steps; expected at least one")),
    Case("agent-missing-step", bad_file(drop_rows(lambda k, c: c[2] == "AGENT" and k == 7)), "SequenceError",
         E(", field 'TRACK_ID': AGENT has no row at step(s) [7]; expected a row at each of the 50 steps")),
    Case("too-short", copy_in(TOO_SHORT, "train/data/too_short_0.csv"), "SequenceError",
         E(", field 'TIMESTAMP': 2 distinct timestamps; expected 50 for this split"),
         blamed="train/data/too_short_0.csv", quarantined=("train/data/too_short_0.csv",)),
    Case("unsorted-rows", bad_file(swap_rows(3, 12)), "SequenceError",
         E(", row 3, field 'TIMESTAMP': rows are not sorted by TIMESTAMP (") + r"[\d.]+ after [\d.]+" + E(") (line 4); expected time-sorted rows")),
    Case("duplicate-track-timestamp", bad_file(duplicate_row(5)), "SequenceError",
         E(", row 5, field 'TRACK_ID': duplicate row for track '00000000-0000-0000-0000-000000000000' at TIMESTAMP ") + r"[\d.]+" + E(" (line 6); expected one row per (TRACK_ID, TIMESTAMP)")),
    Case("5-hz", bad_file(retime(lambda k, t: 315968487.5 + 0.2 * k)), "SequenceError",
         E(", field 'TIMESTAMP': timestamps are not 10 Hz: step ") + r"\d+ → \d+ is 0\.2000 s" + E("; expected 0.1 s ± 0.03 s")),
    Case("timestamp-jump", bad_file(retime(lambda k, t: t + (0.05 if k == 30 else 0.0))), "SequenceError",
         E(", field 'TIMESTAMP': timestamps are not 10 Hz: step ") + r"(29 → 30|30 → 31) is 0\.\d{4} s" + E("; expected 0.1 s ± 0.03 s")),
    Case("unknown-city", bad_file(mapped(lambda c: [*c[:5], "XYZ"] if c[0] != "TIMESTAMP" else c)), "SequenceError",
         E(", field 'CITY_NAME': city ['XYZ']; expected one of ['MIA', 'PIT']")),
    Case("non-utf8", bad_file(non_utf8()), "CsvFormatError", E(", row 5: not valid UTF-8 (byte 0xff at offset ") + r"\d+" + E(") (line 6); expected a UTF-8 CSV")),
    Case("200-mb", oversized, "CsvFormatError",
         E(f": file is 200.0 MB; expected an Argoverse sequence of at most {MAX_CSV_BYTES / 1e6:.0f} MB")),
    Case("truncated-map", edit_map(truncate_map), "MapError",
         r", row (\d+): malformed XML at line \1, column \d+ \(.+\); expected a complete ArgoverseVectorMap document",
         blamed=MAP, quarantined=(PIT_FILE,)),
    Case("lane-missing-node", edit_map(dangling_node), "MapError",
         E(", field 'nd': lane ") + r"\d+" + E(" references missing node '999999'; expected a node id defined in the map"),
         blamed=MAP, quarantined=(PIT_FILE,)),
    Case("no-map-for-city", drop_pit_map, "MapError", E(", field 'CITY_NAME': no vector map for city 'PIT' (have ['MIA']); expected pruned_argoverse_PIT_<ID>_vector_map.xml in the maps folder"),
         blamed=PIT_FILE, quarantined=(PIT_FILE,)),
    Case("no-lanes-near-agent", bad_file(shifted(5000.0)), None, quarantined=()),
    # What pandas (argoverse-api) reads builds; a cut-off row is refused for its field count.
    Case("blank-last-line", bad_file(shifted(1.0) + "\n"), None, quarantined=()),
    Case("crlf-bom-blank-lines", bad_file(b"\xef\xbb\xbf" + (shifted(1.0) + "\n\n").replace("\n", "\r\n").encode()), None, quarantined=()),
    Case("truncated-last-row", bad_file(csv_text([*good_lines()[:-1], ",".join(good_lines()[-1].split(",")[:3])])), "CsvFormatError",
         E(f", row {len(good_lines()) - 1}: 3 of 6 fields (line {len(good_lines())}); expected 6 comma-separated fields ({HEADER})")),
]  # fmt: skip
