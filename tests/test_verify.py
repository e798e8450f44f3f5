"""``verify_cache``: a clean cache verifies; each kind of damage is named by shard and array."""

from __future__ import annotations

import json
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import Any, cast

import numpy as np
import pytest
import typer
from typer.testing import CliRunner

from ftgn.cli.prep.verify import verify
from ftgn.errors import CacheError
from ftgn.pipeline.cache.builder.driver import build_cache
from ftgn.pipeline.cache.store import manifest as mf
from ftgn.pipeline.cache.store.shard_decode import read_shard
from ftgn.pipeline.cache.verify.check import check_cache, verify_cache
from ftgn.pipeline.cache.verify.consistency import check_columns
from ftgn.pipeline.config import CacheConfig

SHARD = "train/shard-00001.zarr"


@pytest.fixture(scope="module")
def built(synth_raw: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("verify") / "cache"
    build_cache(
        synth_raw, synth_raw / "map_files", root, workers=1, config=CacheConfig(scenes_per_shard=8)
    )
    return root


@pytest.fixture
def cache(built: Path, tmp_path: Path) -> Path:
    """A private copy of the built cache root, free to damage."""
    return Path(shutil.copytree(built, tmp_path / "cache"))


def version(root: Path) -> Path:
    return cast(Path, mf.resolve_version(root))  # a local cache: a Path


def _chunk(array_dir: Path) -> Path:
    files = [p for p in (array_dir / "c").rglob("*") if p.is_file()]
    assert len(files) == 1, files
    return files[0]


def test_built_cache_verifies_clean(built: Path) -> None:
    report = check_cache(built)
    assert report.problems == [] and report.warnings == []
    assert report.scenes == 40 and report.shards >= 6
    assert verify_cache(version(built)) == []  # a version folder works as well as the root


def flip_byte(root: Path) -> str:
    f = _chunk(version(root) / SHARD / "lane_xy")
    data = bytearray(f.read_bytes())
    data[len(data) // 2] ^= 0xFF
    f.write_bytes(bytes(data))
    return "lane_xy"


def truncate(root: Path) -> str:
    f = _chunk(version(root) / SHARD / "agent_xy")
    f.write_bytes(f.read_bytes()[: f.stat().st_size // 2])
    return "agent_xy"


def delete_chunk(root: Path) -> str:
    _chunk(version(root) / SHARD / "edge_dst").unlink()
    return "edge_dst"


@pytest.mark.parametrize(
    "damage",
    [flip_byte, truncate, delete_chunk],
    ids=["flipped-byte", "truncated", "deleted-chunk"],
)
def test_damaged_chunk_names_shard_and_array(cache: Path, damage: Callable[[Path], str]) -> None:
    array = damage(cache)
    problems = verify_cache(cache)
    assert problems, "damage went unnoticed"
    assert all(SHARD in p and repr(array) in p for p in problems), problems


def test_deleted_shard_is_named(cache: Path) -> None:
    shutil.rmtree(version(cache) / SHARD)
    assert verify_cache(cache) == [f"{SHARD}: shard folder missing"]


def edit_manifest(root: Path, edit: Callable[[dict[str, Any]], None]) -> None:
    path = version(root) / mf.MANIFEST
    m = json.loads(path.read_text())
    edit(m)
    path.write_text(json.dumps(m))


@pytest.mark.parametrize(
    ("edit", "expected"),
    [
        (
            lambda m: m["splits"]["train"]["shards"][0].update(
                path="../../elsewhere/shard-00000.zarr"
            ),
            "outside the cache version",
        ),
        (
            lambda m: m["splits"]["train"]["shards"][0].update(path="/tmp/shard-00000.zarr"),
            "outside the cache version",
        ),
        (lambda m: m.update(schema_version=99), "manifest schema version 99"),
        (lambda m: m.update(shard_schema_version=7), "shard schema version 7"),
        (lambda m: m.pop("quarantine"), "lacks keys"),
    ],
    ids=["dotdot-path", "absolute-path", "schema-version", "shard-schema-version", "missing-key"],
)
def test_bad_manifest_is_refused(
    cache: Path, edit: Callable[[dict[str, Any]], None], expected: str
) -> None:
    edit_manifest(cache, edit)
    problems = verify_cache(cache)
    assert len(problems) == 1 and expected in problems[0], problems


def test_manifest_counts_that_disagree_with_the_shards(cache: Path) -> None:
    edit_manifest(cache, lambda m: m["splits"]["val"].update(scenes=999))
    problems = verify_cache(cache)
    assert any("split 'val' says 999 scenes" in p for p in problems), problems


def test_leftovers_warn_and_unlisted_shards_fail(cache: Path) -> None:
    v = version(cache)
    (v / "train" / ".shard-00009.zarr.incomplete-123").mkdir()
    report = check_cache(cache)
    assert report.problems == []
    assert len(report.warnings) == 1 and ".incomplete" in report.warnings[0]
    shutil.copytree(v / "train" / "shard-00000.zarr", v / "train" / "shard-00042.zarr")
    assert verify_cache(cache) == [
        "train/shard-00042.zarr: shard folder not listed in the manifest"
    ]


def test_latest_must_name_an_existing_version(cache: Path) -> None:
    (cache / mf.LATEST).write_text("v-0000000000000000\n")
    problems = verify_cache(cache)
    assert problems and "LATEST" in problems[0] and "v-0000000000000000" in problems[0]


def test_missing_path_raises(tmp_path: Path) -> None:
    with pytest.raises(CacheError):
        verify_cache(tmp_path / "nope")


def _set(name: str, index: int, value: int) -> Callable[[dict[str, np.ndarray]], None]:
    def edit(cols: dict[str, np.ndarray]) -> None:
        cols[name][index] = value

    return edit


@pytest.mark.parametrize(
    ("edit", "array"),
    [
        (_set("edge_dst", 0, 30000), "edge_dst"),
        (_set("edge_src", 1, -1), "edge_src"),
        (_set("agent_frame", 0, 20), "agent_frame"),
        (_set("agent_kind", 0, 1), "agent_kind"),
        (_set("lane_turn", 0, 5), "lane_turn"),
        (_set("city", 0, 9), "city"),
        (lambda c: c.update(lane_num_points=np.maximum(c["lane_num_points"], 1) + 9), "lane_xy"),
        (lambda c: c.update(agent_xy=c["agent_xy"][:-1]), "agent_xy"),
        (lambda c: c["lane_xy"].__setitem__((3, 0), np.nan), "lane_xy"),
    ],
    ids=["edge-dst-range", "edge-src-negative", "frame-range", "node0-not-agent", "turn-code",
         "city-code", "lane-counts", "agent-points-short", "nan"],
)  # fmt: skip
def test_column_consistency_names_the_array(
    built: Path, edit: Callable[[dict[str, np.ndarray]], None], array: str
) -> None:
    data = read_shard(version(built) / SHARD)
    cols = {k: v.copy() for k, v in data.columns.items()}
    dims = {"obs_steps": 20, "future_steps": 30, "augment_variants": 0}
    assert check_columns(SHARD, cols, dims=dims, num_scenes=len(data), max_lane_points=10) == []
    edit(cols)
    problems = check_columns(SHARD, cols, dims=dims, num_scenes=len(data), max_lane_points=10)
    assert problems and any(f"array {array!r}" in p for p in problems), problems
    assert all(p.startswith(f"{SHARD}: array ") for p in problems)


def test_cli_verify_exit_codes(cache: Path) -> None:
    app = typer.Typer()
    app.command("verify")(verify)
    app.command("other")(lambda: None)  # keep "verify" a subcommand
    runner = CliRunner()
    ok = runner.invoke(app, ["verify", "--cache", str(cache)])
    assert ok.exit_code == 0, ok.output
    assert "ok" in ok.output and "40 scenes" in ok.output
    truncate(cache)
    bad = runner.invoke(app, ["verify", "--cache", str(cache)])
    assert bad.exit_code == 1
    assert f"{SHARD}: array 'agent_xy' checksum mismatch" in bad.output
    missing = runner.invoke(app, ["verify", "--cache", str(cache / "nope")])
    assert missing.exit_code == 2 and "error:" in missing.output  # no such path: a usage error
