"""The scene index: written with the manifest, equal to the shards and the inputs, verified,
built for an old version by ``ftgn-prep index``, and what ``stats`` reads."""

from __future__ import annotations

import hashlib
import importlib.util
import json
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl
import pytest
from helpers import cache_files
from typer.testing import CliRunner

import ftgn.schemas
from ftgn.cli.prep import app
from ftgn.errors import CacheError
from ftgn.pipeline.cache.builder.driver import build_cache
from ftgn.pipeline.cache.index import columns as ix
from ftgn.pipeline.cache.index import scene_index as indexer
from ftgn.pipeline.cache.read.split_reader import open_cache
from ftgn.pipeline.cache.store import manifest as mf
from ftgn.pipeline.cache.store.version_id import shard_code_modules
from ftgn.pipeline.cache.summary.stats import cache_stats
from ftgn.pipeline.cache.verify.check import check_cache
from ftgn.pipeline.config import CacheConfig

SCHEMA = json.loads(
    (Path(ftgn.schemas.__file__).parent / "derived" / "scene_index_v1.json").read_text()
)
CFG = CacheConfig(scenes_per_shard=8)


@pytest.fixture(scope="module")
def raw(synth_raw: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The session's synthetic data plus one broken input per split that has ground truth."""
    out = Path(shutil.copytree(synth_raw, tmp_path_factory.mktemp("index") / "raw"))
    (out / "train" / "data" / "0.csv").write_text("A,B\n1,2\n")
    (out / "val" / "data" / "0.csv").write_text("")
    return out


@pytest.fixture(scope="module")
def built(raw: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("index-cache") / "cache"
    build_cache(raw, raw / "map_files", root, workers=1, config=CFG)
    return root


@pytest.fixture
def cache(built: Path, tmp_path: Path) -> Path:
    """A private copy of the built cache root."""
    return Path(shutil.copytree(built, tmp_path / "cache"))


def table_of(root: Path) -> pl.DataFrame:
    version = mf.find_version(root)
    table = ix.read_index(version, mf.read_manifest(version))
    assert table is not None
    return table


def test_index_columns_are_the_schema_files(built: Path) -> None:
    table = table_of(built)
    assert list(table.columns) == list(SCHEMA["columns"])
    assert {k: str(v) for k, v in table.schema.items()} == {
        k: str(getattr(pl, c["dtype"])()) for k, c in SCHEMA["columns"].items()
    }
    for name, spec in SCHEMA["columns"].items():
        if not spec["nullable"]:
            assert table[name].null_count() == 0, name
    assert SCHEMA["definitions"]["turn_threshold_deg"]["value"] == ix.TURN_THRESHOLD_DEG
    assert SCHEMA["definitions"]["stop_speed_mps"]["value"] == ix.STOP_SPEED_MPS


def test_index_is_written_with_the_manifest_and_matches_the_shards(built: Path, raw: Path) -> None:
    version = mf.find_version(built)
    manifest = mf.read_manifest(version)
    blob = (Path(version.location) / "index.parquet").read_bytes()
    assert manifest["index"] == {"path": "index.parquet", "rows": 40 + 2, "schema_version": 1,
                                 "sha256": hashlib.sha256(blob).hexdigest(),
                                 "definitions": ix.DEFINITIONS}  # fmt: skip
    table = table_of(built)
    for split in manifest["splits"]:
        rows = ix.scenes_of(table, split)
        cache = open_cache(built, split)
        scenes = list(cache)
        assert rows["scene_id"].to_list() == [s.scene_id for s in scenes]  # row i is scene i
        assert rows["city"].to_list() == [s.city for s in scenes]
        assert rows["num_agents"].to_list() == [s.num_agents for s in scenes]
        assert rows["num_edges"].to_list() == [s.num_edges for s in scenes]
        for i, (shard, row) in enumerate(rows.select("shard", "row").iter_rows()):
            assert cache.locate(i) == (shard, row)
        for f, sha in rows.select("source_file", "source_sha256").iter_rows():
            assert Path(f).stem in {s.scene_id for s in scenes}
            assert sha == hashlib.sha256((raw / f).read_bytes()).hexdigest()
    bad = table.filter(pl.col("quarantined"))
    assert sorted(bad.select("split", "source_file", "quarantine_kind").iter_rows()) == sorted(
        (q["split"], q["file"], q["kind"]) for q in manifest["quarantine"]
    )
    assert bad["scene_id"].null_count() == bad.height == 2
    test = ix.scenes_of(table, "test")
    assert test["agent_turns"].null_count() == test.height  # no ground truth, no answer


def test_index_is_not_part_of_the_version_id_or_the_code_version(raw: Path, tmp_path: Path) -> None:
    """The index's modules and schema are outside what the code version hashes, and the same
    build gives the same index bytes for any worker count."""
    for module in (
        "index.columns",
        "index.scene_index",
        "views.make",
        "views.spec",
        "read.shard_sources",
        "summary.lineage",
        "verify.derived_checks",
    ):
        assert importlib.util.find_spec(f"ftgn.pipeline.cache.{module}") is not None, module
        assert f"ftgn.pipeline.cache.{module}" not in shard_code_modules()
    assert "ftgn.schemas.derived" not in shard_code_modules()
    hashed = sorted(Path(ftgn.schemas.__file__).resolve().parent.glob("*.json"))  # code_version's
    assert not [p for p in hashed if p.name.startswith(("scene_index", "view_manifest"))]
    one = build_cache(raw, raw / "map_files", tmp_path / "a", workers=1, config=CFG)
    two = build_cache(raw, raw / "map_files", tmp_path / "b", workers=2, config=CFG)
    assert one.version_id == two.version_id
    assert cache_files(tmp_path / "a") == cache_files(tmp_path / "b")


def _path(points: list[tuple[float, float]]) -> np.ndarray:
    return np.asarray(points, np.float32)


def motion(observed: np.ndarray, future: np.ndarray) -> tuple[float, float]:
    """(heading change deg, final speed m/s) of one AGENT with these (T, 2) points at 10 Hz."""
    c = {
        "scene_num_agents": np.array([1]), "agent_num_points": np.array([len(observed)]),
        "agent_frame": np.arange(len(observed)), "agent_xy": observed,
        "obs_time_s": np.arange(len(observed))[None] * 0.1, "future_xy": future[None],
    }  # fmt: skip
    m = ix.agent_motion(c, 0.1)
    return float(m["agent_heading_change_deg"][0]), float(m["agent_final_speed_mps"][0])


STRAIGHT_OBS = _path([(0, -1.0 * (19 - t)) for t in range(20)])  # 10 m/s along +y


@pytest.mark.parametrize(
    ("future", "turn_deg", "turns", "stops"),
    [
        (_path([(0, 1.0 * (t + 1)) for t in range(30)]), 0.0, False, False),
        (_path([(-1.0 * (t + 1), 0) for t in range(30)]), 90.0, True, False),  # left: +x → -x
        (_path([(1.0 * (t + 1), 0) for t in range(30)]), -90.0, True, False),
        (_path([(0, -1.0 * (t + 1)) for t in range(30)]), 180.0, True, False),  # a U-turn
        (_path([(0.3 * (t + 1), 1.0 * (t + 1)) for t in range(30)]), -16.7, False, False),
        # drives 2 s, then stands: the last moving window gives the heading, the end the speed
        (_path([(0, 1.0 * min(t + 1, 20)) for t in range(30)]), 0.0, False, True),
        # turns left, then stands still for the last second
        (_path([(-1.0 * min(t + 1, 20), 0) for t in range(30)]), 90.0, True, True),
    ],
    ids=["straight", "left", "right", "u-turn", "drift-17deg", "stops", "turns-then-stops"],
)
def test_turn_and_stop_definitions(
    future: np.ndarray, turn_deg: float, turns: bool, stops: bool
) -> None:
    change, final = motion(STRAIGHT_OBS, future)
    assert change == pytest.approx(turn_deg, abs=0.1)
    assert (abs(change) >= ix.TURN_THRESHOLD_DEG) == turns
    assert (final < ix.STOP_SPEED_MPS) == stops


def test_a_standing_agent_has_no_heading_change() -> None:
    standing = _path([(0, 0.01 * t) for t in range(20)])
    change, final = motion(standing, _path([(0, 0.01 * t) for t in range(30)]))
    assert np.isnan(change) and final < ix.STOP_SPEED_MPS
    c = {"scene_id": np.frombuffer(b"x", np.uint8), "city": np.array([1], np.int8),
         "scene_num_agents": np.array([1]), "scene_num_lanes": np.array([0]),
         "frame_num_edges": np.zeros((1, 20), np.uint16), "agent_num_points": np.array([20]),
         "lane_num_points": np.zeros(0), "agent_frame": np.arange(20), "agent_xy": standing,
         "obs_time_s": np.arange(20)[None] * 0.1,
         "future_xy": _path([(0, 0.01 * t) for t in range(30)])[None]}  # fmt: skip
    row = ix.scene_rows(c, split="train", shard=0, dt_s=0.1)
    assert row["agent_heading_change_deg"].to_list() == [None]  # null, not NaN, for SQL
    assert row["agent_turns"].to_list() == [False] and row["agent_stops"].to_list() == [True]


def test_stats_read_the_index_and_decode_no_shard(
    built: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from ftgn.pipeline.cache.store import shard_decode

    expected = cache_stats(built)

    def no_decoding(*a: object, **k: object) -> None:
        raise AssertionError("stats decoded a shard")

    monkeypatch.setattr(shard_decode, "decode_arrays", no_decoding)
    monkeypatch.setattr(indexer, "read_columns", no_decoding)
    assert cache_stats(built) == expected
    train = expected["splits"]["train"]
    rows = ix.scenes_of(table_of(built), "train")
    assert train["agent_turns"] == rows["agent_turns"].sum()
    assert train["agent_stops"] == rows["agent_stops"].sum()


def _make_old(root: Path) -> Path:
    """Turn a version into one built before the index: no file, no manifest entry."""
    version = Path(mf.resolve_version(root))
    manifest = json.loads((version / "manifest.json").read_text())
    del manifest["index"]
    (version / "manifest.json").write_text(json.dumps(manifest, indent=1, sort_keys=True))
    (version / "index.parquet").unlink()
    return version


def test_index_command_indexes_an_old_version(cache: Path, built: Path, raw: Path) -> None:
    expected_stats = cache_stats(built)
    version = _make_old(cache)
    report = check_cache(cache)
    assert report.problems == [] and [w for w in report.warnings if "no scene index" in w]
    assert cache_stats(cache) == {**expected_stats, "path": str(version)}  # computed in memory
    runner = CliRunner()
    res = runner.invoke(app, ["index", "--cache", str(cache)])
    assert res.exit_code == 0 and "without input hashes" in res.output, res.output
    without = table_of(cache)
    full = table_of(built)
    assert without.drop("source_sha256").equals(full.drop("source_sha256"))
    assert without["source_sha256"].null_count() == without.height
    res = runner.invoke(app, ["index", "--cache", str(cache), "--raw", str(raw)])
    assert res.exit_code == 0 and "with input hashes" in res.output, res.output
    assert cache_files(cache) == cache_files(built)  # the build's index and manifest, exactly
    res = runner.invoke(app, ["index", "--cache", str(cache)])
    assert res.exit_code == 0 and "up to date" in res.output


def test_index_command_refuses_other_raw_data(cache: Path, raw: Path, tmp_path: Path) -> None:
    other = Path(shutil.copytree(raw, tmp_path / "other"))
    f = sorted((other / "train" / "data").glob("*.csv"))[3]
    f.write_text(f.read_text().replace(",", ", ", 1))
    res = CliRunner().invoke(app, ["index", "--cache", str(cache), "--raw", str(other)])
    assert res.exit_code == 1 and "not the ones this version was built from" in res.output
    res = CliRunner().invoke(app, ["index", "--cache", str(cache), "--raw", str(tmp_path / "no")])
    assert res.exit_code == 2


def _rewrite_index(root: Path, table: pl.DataFrame, *, fix_checksum: bool) -> None:
    version = Path(mf.resolve_version(root))
    blob = ix.index_bytes(table)
    (version / "index.parquet").write_bytes(blob)
    if fix_checksum:
        manifest = json.loads((version / "manifest.json").read_text())
        manifest["index"] = ix.index_entry(blob, table.height)
        (version / "manifest.json").write_text(json.dumps(manifest))


def test_verify_recomputes_the_index_from_the_shards(cache: Path) -> None:
    table = table_of(cache)
    forged = table.with_columns(
        agent_speed_mps=pl.when(pl.int_range(pl.len()) == 7).then(99.0)
        .otherwise(pl.col("agent_speed_mps"))
    )  # fmt: skip
    _rewrite_index(cache, forged, fix_checksum=True)  # a consistent forgery: only verify sees it
    problems = check_cache(cache).problems
    assert len(problems) == 1 and "index column 'agent_speed_mps' disagrees" in problems[0]
    _rewrite_index(cache, table.head(10), fix_checksum=False)
    problems = check_cache(cache).problems
    assert problems and "scene index checksum mismatch" in problems[0]
    with pytest.raises(CacheError, match="checksum mismatch"):
        cache_stats(cache)
    version = Path(mf.resolve_version(cache))
    manifest = json.loads((version / "manifest.json").read_text())
    changed = {**ix.DEFINITIONS, "turn_threshold_deg": 45.0}  # another ftgn's definition of a turn
    manifest["index"] = {
        **ix.index_entry(ix.index_bytes(table), table.height),
        "definitions": changed,
    }
    (version / "index.parquet").write_bytes(ix.index_bytes(table))
    (version / "manifest.json").write_text(json.dumps(manifest))
    assert "made with definitions" in check_cache(cache).problems[0]
    manifest["index"]["definitions"] = ix.DEFINITIONS
    (version / "manifest.json").write_text(json.dumps(manifest))
    assert check_cache(cache).problems == []
    (version / "index.parquet").unlink()
    assert "scene index missing" in check_cache(cache).problems[0]
    res = CliRunner().invoke(app, ["index", "--cache", str(cache)])  # rebuilds a damaged index
    assert res.exit_code == 0 and check_cache(cache).problems == []


def test_rerun_of_a_finished_build_keeps_its_index(
    built: Path, raw: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A build never hashes the inputs a second time for its index: the plan's hashes serve, also
    when a rerun finds the version complete but its index damaged."""
    root = Path(shutil.copytree(built, tmp_path / "cache"))
    calls: list[int] = []
    original = indexer.input_hashes

    def counting(*a: Any, **k: Any) -> dict[str, str]:
        calls.append(1)
        return original(*a, **k)

    monkeypatch.setattr(indexer, "input_hashes", counting)
    report = build_cache(raw, raw / "map_files", root, workers=1, config=CFG)
    assert report.up_to_date and calls == []
    assert cache_files(root) == cache_files(built)
    (Path(mf.resolve_version(root)) / "index.parquet").unlink()  # damaged: the rerun rebuilds it
    assert build_cache(raw, raw / "map_files", root, workers=1, config=CFG).up_to_date
    assert calls == [] and cache_files(root) == cache_files(built)
