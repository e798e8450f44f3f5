"""Fuzzing the raw readers: arbitrary or mutated bytes only ever raise ftgn's own typed errors.

Inputs are arbitrary bytes and mutations of the tiny fixtures (flipped and inserted bytes,
truncations, lines dropped or repeated, cells and attributes replaced by awkward tokens). A reader
may accept an input (then its output is checked for the invariants the next stage relies on) or
raise an :class:`InputError`; anything else (a crash, a panic, an untyped exception, a hang past
the deadline) fails. The map reader is fuzzed through the AV1 format's :class:`MapStore`, which
also builds the lane index, since that is what a build calls. Entity-expansion bombs are refused by expat
(2.4.1 and later), which the last tests pin down.

Bounded for CI: 200 examples per test with a per-example deadline; the examples are derandomized
so a CI run is reproducible (run with ``--hypothesis-seed=N`` and a larger ``max_examples`` for a
longer fuzz).
"""

from __future__ import annotations

import re
from datetime import timedelta
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from ftgn.errors import InputError
from ftgn.pipeline.av1.sequence import read_sequence
from ftgn.pipeline.config import SceneConfig
from ftgn.pipeline.format_registry import get_format

pytestmark = pytest.mark.slow  # fuzzing: `make test`, not `make test-fast`

TINY = Path(__file__).parent / "data" / "av1_tiny"
GOOD_CSV = (TINY / "train" / "data" / "101.csv").read_bytes()
GOOD_TEST_CSV = (TINY / "test_obs" / "data" / "201.csv").read_bytes()
GOOD_MAP = (TINY / "map_files" / "pruned_argoverse_MIA_10316_vector_map.xml").read_bytes()
CONFIG = SceneConfig()
AV1 = get_format("av1")
FUZZ = settings(
    max_examples=200,
    deadline=timedelta(seconds=2),  # generous for a shared CI machine; a hang is far beyond
    derandomize=True,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
    database=None,
)
TOKENS = [
    b"", b" ", b"nan", b"NaN", b"inf", b"-inf", b"1e309", b"-0", b"0x10", b"1_000", b"None",
    b"AGENT", b"AV", b"OTHERS", b"MIA", b"PIT", b'"', b'"a,b"', b",", b"\n", b"\r\n", b"\r",
    b"\x00", b"\xff", b"\xef\xbb\xbf", b"99999999999999999999999", b"-1", b"1.5", b"&amp;",
    b"<", b">", b"]]>", b"&#0;", b"&#x110000;", "é".encode(), "\u2028".encode(),
]  # fmt: skip


@st.composite
def mutated(draw: st.DrawFn, base: bytes) -> bytes:
    """``base`` after 1-4 random edits."""
    data = bytearray(base)
    for _ in range(draw(st.integers(1, 4))):
        n = len(data)
        i = draw(st.integers(0, max(n - 1, 0)))
        op = draw(st.sampled_from(["flip", "insert", "delete", "truncate", "token", "lines"]))
        if op == "flip" and n:
            data[i] ^= 1 << draw(st.integers(0, 7))
        elif op == "insert":
            data[i:i] = draw(st.binary(min_size=1, max_size=8))
        elif op == "delete":
            del data[i : i + draw(st.integers(1, 64))]
        elif op == "truncate":
            del data[i:]
        elif op == "token":
            # Replace one field (CSV cell or XML attribute value) by an awkward token.
            cuts = [m.start() for m in re.finditer(rb'[,"\n]', bytes(data))] or [0]
            a = draw(st.sampled_from(cuts))
            b = next((c for c in cuts if c > a), len(data))
            data[a + 1 : b] = draw(st.sampled_from(TOKENS))
        elif op == "lines":
            lines = bytes(data).split(b"\n")
            j = draw(st.integers(0, len(lines) - 1))
            k = draw(st.integers(0, len(lines) - 1))
            action = draw(st.sampled_from(["drop", "repeat", "swap"]))
            if action == "drop":
                del lines[j]
            elif action == "repeat":
                lines.insert(j, lines[k])
            else:
                lines[j], lines[k] = lines[k], lines[j]
            data = bytearray(b"\n".join(lines))
    return bytes(data)


@pytest.fixture(scope="module")
def scratch(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("fuzz")


def read_csv_or_typed_error(path: Path, data: bytes, split: str) -> None:
    path.write_bytes(data)
    try:
        raw = read_sequence(path, split, CONFIG)
    except InputError as exc:
        assert str(exc).startswith(str(path)), str(exc)
        return
    # Accepted: the invariants the scene builder relies on.
    steps = CONFIG.for_split(split).total_steps
    assert raw.frame_time_s.shape == (steps,)
    assert raw.track_kind[0] == 0 and raw.track_kind[1] == 1
    assert np.diff(raw.track_offsets[:2]).tolist() == [steps]
    assert np.isfinite(raw.city_xy).all()


@FUZZ
@given(st.binary(max_size=4096))
@example(b"")
@example(b"\xef\xbb\xbf" + GOOD_CSV)
@example(GOOD_CSV.replace(b"\n", b"\r\n"))
@example(GOOD_CSV.replace(b",AGENT,", b',"AGENT",'))
def test_csv_arbitrary_bytes(scratch: Path, data: bytes) -> None:
    read_csv_or_typed_error(scratch / "arbitrary.csv", data, "train")


@FUZZ
@given(mutated(GOOD_CSV))
def test_csv_mutated(scratch: Path, data: bytes) -> None:
    read_csv_or_typed_error(scratch / "mutated.csv", data, "train")


@FUZZ
@given(mutated(GOOD_TEST_CSV))
def test_csv_mutated_test_split(scratch: Path, data: bytes) -> None:
    read_csv_or_typed_error(scratch / "mutated_test.csv", data, "test")


def read_map_or_typed_error(path: Path, data: bytes) -> None:
    path.write_bytes(data)
    try:
        index = AV1.open_maps({"MIA": path})["MIA"]
    except InputError as exc:
        assert str(exc).startswith(str(path)), str(exc)
        return
    t = index.table
    assert len(t) >= 1 and np.all(np.diff(t.lane_id) > 0)
    assert np.all(np.diff(t.centerline_offsets) >= 2)
    assert np.isfinite(t.centerline_xy).all()
    index.query(t.centerline_xy[:3], 50.0)


@FUZZ
@given(st.binary(max_size=4096))
@example(b"")
@example(b"<ArgoverseVectorMap/>")
@example(GOOD_MAP[: len(GOOD_MAP) // 2])
def test_map_arbitrary_bytes(scratch: Path, data: bytes) -> None:
    read_map_or_typed_error(scratch / "arbitrary.xml", data)


@FUZZ
@given(mutated(GOOD_MAP))
@example(GOOD_MAP.replace(b'lane_id="', b'lane_id="99999999999999999999', 1))
@example(GOOD_MAP.replace(b'x="3000.0000"', b'x="nan"', 1))
@example(GOOD_MAP.replace(b'x="3000.0000"', b'x="1e400"', 1))
@example(GOOD_MAP.replace(b'encoding="UTF-8"', b'encoding="TTF-8"', 1))
@example(GOOD_MAP.replace(b'encoding="UTF-8"', b'encoding="UTF-16"', 1))
def test_map_mutated(scratch: Path, data: bytes) -> None:
    read_map_or_typed_error(scratch / "mutated.xml", data)


BILLION_LAUGHS = (
    b'<?xml version="1.0"?>\n<!DOCTYPE m [\n<!ENTITY l0 "lol">\n'
    + b"".join(b'<!ENTITY l%d "%s">\n' % (i, b"&l%d;" % (i - 1) * 10) for i in range(1, 10))
    + b']>\n<ArgoverseVectorMap><node id="1" x="&l9;" y="0"/></ArgoverseVectorMap>\n'
)
QUADRATIC = (
    b'<?xml version="1.0"?>\n<!DOCTYPE m [<!ENTITY a "' + b"x" * 50_000 + b'">]>\n'
    b'<ArgoverseVectorMap><node id="1" x="0" y="' + b"&a;" * 50_000 + b'"/></ArgoverseVectorMap>'
)
EXTERNAL = (
    b'<?xml version="1.0"?>\n<!DOCTYPE m [<!ENTITY e SYSTEM "file:///etc/passwd">]>\n'
    b'<ArgoverseVectorMap><node id="&e;" x="0" y="0"/></ArgoverseVectorMap>'
)


@pytest.mark.timeout(30)
@pytest.mark.parametrize(
    ("data", "reason"),
    [
        (BILLION_LAUGHS, "amplification"),
        (QUADRATIC, "amplification"),
        (EXTERNAL, "external entity"),
    ],
    ids=["billion-laughs", "quadratic-blowup", "external-entity"],
)
def test_entity_bombs_are_refused(scratch: Path, data: bytes, reason: str) -> None:
    path = scratch / "bomb.xml"
    path.write_bytes(data)
    with pytest.raises(InputError, match=f"malformed XML .*{reason}"):
        AV1.open_maps({"MIA": path})["MIA"]
