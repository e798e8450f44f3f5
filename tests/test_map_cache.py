"""The parsed-map cache: served by content, verified on read, never a stale or corrupt table."""

from __future__ import annotations

import shutil
from collections.abc import Callable
from dataclasses import fields, replace
from pathlib import Path

import numpy as np
import pytest

from ftgn.errors import MapError
from ftgn.pipeline import parsed_maps as map_cache
from ftgn.pipeline.av1.vector_map import VectorMaps, read_vector_map
from ftgn.pipeline.records import LaneTable

TINY_MAPS = Path(__file__).parent / "data" / "av1_tiny" / "map_files"
MIA = "pruned_argoverse_MIA_10316_vector_map.xml"


def same_table(a: LaneTable, b: LaneTable) -> bool:
    for f in fields(LaneTable):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if isinstance(x, np.ndarray) or isinstance(y, np.ndarray):
            if not isinstance(x, np.ndarray) or not isinstance(y, np.ndarray):
                return False
            if x.dtype != y.dtype or not np.array_equal(x, y):
                return False
        elif x != y:
            return False
    return True


@pytest.fixture
def maps(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """A copy of the tiny MIA map and an empty map cache at ``tmp_path/cache``."""
    folder = tmp_path / "maps"
    folder.mkdir()
    shutil.copy(TINY_MAPS / MIA, folder / MIA)
    monkeypatch.setenv(map_cache.CACHE_ENV, str(tmp_path / "cache"))
    return folder


def counting_parser(calls: list[str]) -> Callable[[Path, str], LaneTable]:
    def parse(path: Path, city: str) -> LaneTable:
        calls.append(city)
        return read_vector_map(path, city)

    return parse


def test_second_read_is_served_from_the_cache(maps: Path, tmp_path: Path) -> None:
    calls: list[str] = []
    first = map_cache.cached_table(maps / MIA, "MIA", counting_parser(calls))
    second = map_cache.cached_table(maps / MIA, "MIA", counting_parser(calls))
    assert calls == ["MIA"]
    assert same_table(first, second) and same_table(second, read_vector_map(maps / MIA, "MIA"))
    assert len(list((tmp_path / "cache").glob("*.npz"))) == 1
    assert not list((tmp_path / "cache").glob(".*"))  # no temporary file left


def test_vector_maps_use_the_cache(maps: Path, tmp_path: Path) -> None:
    table = VectorMaps.of({"MIA": maps / MIA}).load("MIA")
    assert len(list((tmp_path / "cache").glob("*.json"))) == 1
    assert same_table(table, VectorMaps.of({"MIA": maps / MIA}).load("MIA"))


def test_edited_map_is_a_new_entry(maps: Path) -> None:
    calls: list[str] = []
    map_cache.cached_table(maps / MIA, "MIA", counting_parser(calls))
    text = (maps / MIA).read_text()
    (maps / MIA).write_text(text.replace('x="', 'x="1', 1))
    edited = map_cache.cached_table(maps / MIA, "MIA", counting_parser(calls))
    assert calls == ["MIA", "MIA"]
    assert same_table(edited, read_vector_map(maps / MIA, "MIA"))


def test_corrupt_entry_is_not_served(maps: Path, tmp_path: Path) -> None:
    calls: list[str] = []
    map_cache.cached_table(maps / MIA, "MIA", counting_parser(calls))
    (npz,) = (tmp_path / "cache").glob("*.npz")
    data = bytearray(npz.read_bytes())
    data[len(data) // 2] ^= 0xFF
    npz.write_bytes(bytes(data))
    table = map_cache.cached_table(maps / MIA, "MIA", counting_parser(calls))
    assert calls == ["MIA", "MIA"]  # parsed again, and the entry rewritten
    assert same_table(table, read_vector_map(maps / MIA, "MIA"))
    assert map_cache.read_entry(tmp_path / "cache", npz.stem, "MIA") is not None


def test_broken_map_is_not_cached(maps: Path, tmp_path: Path) -> None:
    (maps / MIA).write_text((maps / MIA).read_text()[:500])
    for _ in range(2):
        with pytest.raises(MapError, match="malformed XML"):
            map_cache.cached_table(maps / MIA, "MIA", read_vector_map)
    assert not (tmp_path / "cache").exists() or not list((tmp_path / "cache").iterdir())


@pytest.mark.parametrize("value", ["off", "0", ""])
def test_cache_can_be_turned_off(maps: Path, monkeypatch: pytest.MonkeyPatch, value: str) -> None:
    monkeypatch.setenv(map_cache.CACHE_ENV, value)
    assert map_cache.cache_dir() is None
    calls: list[str] = []
    for _ in range(2):
        map_cache.cached_table(maps / MIA, "MIA", counting_parser(calls))
    assert calls == ["MIA", "MIA"]


def test_default_location_is_the_user_cache(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    monkeypatch.delenv(map_cache.CACHE_ENV)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert map_cache.cache_dir() == tmp_path / "ftgn" / "maps"


def test_unwritable_cache_still_parses(
    maps: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    monkeypatch.setenv(map_cache.CACHE_ENV, str(blocker / "cache"))
    table = map_cache.cached_table(maps / MIA, "MIA", read_vector_map)
    assert same_table(table, read_vector_map(maps / MIA, "MIA"))


def test_optional_lane_attributes_round_trip() -> None:
    """AV1 tables have no lane types or marks (None) and AV2's have them: both come back as
    they went in (a None stored as an object array could not be read without pickle)."""
    plain = read_vector_map(TINY_MAPS / MIA, "MIA")
    assert plain.lane_type is None
    n = len(plain)
    typed = replace(plain, lane_type=np.ones(n, np.int8), left_mark=np.full(n, 2, np.int8),
                    right_mark=np.full(n, 3, np.int8))  # fmt: skip
    for table in (plain, typed):
        back = map_cache._decode(map_cache._encode(table), "MIA")
        assert same_table(back, table)
