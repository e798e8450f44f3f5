"""``cache_stats`` agrees with a scene-by-scene walk of ``open_cache``; the CLI's JSON parses."""

from __future__ import annotations

import json
import shutil
from collections import Counter
from pathlib import Path
from typing import Any, cast

import numpy as np
import pytest
import typer
from typer.testing import CliRunner

from ftgn.cli.prep.stats import stats
from ftgn.pipeline.cache.builder.driver import build_cache
from ftgn.pipeline.cache.read.split_reader import open_cache
from ftgn.pipeline.cache.summary.stats import cache_stats, distribution
from ftgn.pipeline.config import CacheConfig
from ftgn.pipeline.records import SceneRecord


@pytest.fixture(scope="module")
def built(synth_raw: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The session's synthetic data plus two bad files, cached in shards of 8."""
    tmp = tmp_path_factory.mktemp("stats")
    raw = Path(shutil.copytree(synth_raw, tmp / "raw"))
    # Named to sort first: a shard of only bad files is not what this module tests.
    (raw / "train" / "data" / "0.csv").write_text("A,B\n1,2\n")
    (raw / "val" / "data" / "0.csv").write_text("")
    root = tmp / "cache"
    build_cache(raw, raw / "map_files", root, workers=1, config=CacheConfig(scenes_per_shard=8))
    return root


@pytest.fixture(scope="module")
def result(built: Path) -> dict[str, Any]:
    return cache_stats(built)


def walk(scene: SceneRecord) -> dict[str, float]:
    """The per-scene numbers, computed independently from one record."""
    pts = scene.agent_points(0)
    frames = scene.agent_frame[scene.agent_offsets[0] : scene.agent_offsets[1]]
    dt = float(scene.obs_time_s[frames[-1]]) - float(scene.obs_time_s[frames[-2]])
    out = {
        "agents": scene.num_agents,
        "lanes": scene.num_lanes,
        "vectors": sum(len(scene.agent_points(k)) - 1 for k in range(scene.num_agents))
        + sum(len(scene.lane_points(k)) - 1 for k in range(scene.num_lanes)),
        "edges": scene.num_edges,
        "agent_speed_mps": float(np.hypot(*(pts[-1].astype(float) - pts[-2]))) / dt,
    }
    if scene.future_xy.shape[0]:
        out["future_displacement_m"] = float(np.hypot(*scene.future_xy[-1].astype(float)))
    return out


@pytest.mark.parametrize("split", ["train", "val", "test"])
def test_stats_equal_a_scene_walk(built: Path, result: dict[str, Any], split: str) -> None:
    cache = open_cache(built, split)
    scenes = list(cache)
    got = result["splits"][split]
    assert got["scenes"] == len(scenes) == len(cache)
    assert got["shards"] == cache.num_shards
    assert got["cities"] == dict(sorted(Counter(s.city for s in scenes).items()))
    values = [walk(s) for s in scenes]
    for key in ("agents", "lanes", "vectors", "edges", "agent_speed_mps", "future_displacement_m"):
        d = got["per_scene"].get(key) or got[key]
        column = [v[key] for v in values if key in v]
        if not column:
            assert split == "test" and d == {"count": 0}
            continue
        want = distribution(np.array(column))
        assert d["count"] == len(column)
        for q in ("min", "median", "p95", "max"):
            assert d[q] == pytest.approx(want[q], rel=1e-5), (key, q)
        assert sum(d["hist"]["counts"]) == len(column)
        assert len(d["hist"]["edges"]) == len(d["hist"]["counts"]) + 1
    disk = sum(
        f.stat().st_size
        for s in cache.shards
        for f in (cast(Path, cache.root) / s.path).rglob("*")  # a local cache
        if f.is_file()
    )
    assert got["bytes"] == disk
    assert got["bytes_per_scene"] == pytest.approx(disk / len(scenes))


def test_quarantine_counts(result: dict[str, Any]) -> None:
    assert result["quarantine"] == {
        "total": 2,
        "by_kind": {"CsvFormatError": 2},
        "by_split": {"train": 1, "val": 1},
    }


def test_distribution_of_constant_and_empty() -> None:
    d = distribution(np.array([3.0, 3.0, np.nan]))
    assert (d["count"], d["min"], d["median"], d["p95"], d["max"]) == (2, 3.0, 3.0, 3.0, 3.0)
    assert sum(d["hist"]["counts"]) == 2
    assert distribution(np.zeros(0)) == {"count": 0}


def app() -> typer.Typer:
    a = typer.Typer()
    a.command("stats")(stats)
    a.command("other")(lambda: None)  # keep "stats" a subcommand
    return a


def test_cli_json_parses(built: Path, result: dict[str, Any], tmp_path: Path) -> None:
    png = tmp_path / "hist.png"
    out = CliRunner().invoke(app(), ["stats", "--cache", str(built), "--json", "--png", str(png)])
    assert out.exit_code == 0, out.output
    parsed = json.loads(out.stdout)
    assert parsed == json.loads(json.dumps(result))
    assert png.stat().st_size > 20_000


def test_cli_tables(built: Path) -> None:
    out = CliRunner().invoke(app(), ["stats", "--cache", str(built)])
    assert out.exit_code == 0, out.output
    for text in ("per-scene distributions", "AGENT speed", "CsvFormatError", "train"):
        assert text in out.output


def test_cli_not_a_cache(tmp_path: Path) -> None:
    out = CliRunner().invoke(app(), ["stats", "--cache", str(tmp_path)])
    assert out.exit_code == 2 and "error:" in out.output  # not a cache: a usage error
