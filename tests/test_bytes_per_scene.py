"""One bytes-per-scene figure: build-cache's table and ``stats`` agree, with the manifest and disk."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest
from typer.testing import CliRunner

from ftgn.cli.prep import app
from ftgn.pipeline.cache.store import manifest as mf
from ftgn.pipeline.cache.store.shard_layout import SHARD_INFO, shard_bytes
from ftgn.pipeline.cache.summary.stats import BYTES_PER_SCENE


@pytest.fixture(scope="module")
def built(synth_raw: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, str]:
    """(cache root, build-cache's output)."""
    root = tmp_path_factory.mktemp("bytes") / "cache"
    args = ["build-cache", str(synth_raw), "--maps", str(synth_raw / "map_files"),
            "--cache", str(root), "--workers", "1", "--scenes-per-shard", "7"]  # fmt: skip
    res = CliRunner().invoke(app, args)
    assert res.exit_code == 0, res.output
    return root, res.output


def _table_bytes_per_scene(output: str) -> dict[str, str]:
    """split → the bytes/scene cell of build-cache's table (its last column)."""
    rows = {}
    for line in output.splitlines():
        cells = [c.strip() for c in re.split(r"[│┃|]", line) if c.strip()]
        if len(cells) == 7 and cells[0] in ("train", "val", "test"):
            rows[cells[0]] = cells[-1]
    return rows


def test_build_cache_and_stats_report_the_same_bytes_per_scene(built: tuple[Path, str]) -> None:
    root, output = built
    table = _table_bytes_per_scene(output)
    res = CliRunner().invoke(app, ["stats", "--cache", str(root), "--json"])
    assert res.exit_code == 0, res.output
    stats = json.loads(res.stdout)["splits"]
    assert set(table) == set(stats) == {"train", "val", "test"}
    for split, s in stats.items():
        assert table[split] == f"{s['bytes_per_scene']:,.0f}", split
        # The definition: every byte of the split's shard folders, sidecars included.
        folders = [p for p in (Path(mf.resolve_version(root)) / split).iterdir()]
        disk = sum(f.stat().st_size for d in folders for f in d.rglob("*") if f.is_file())
        assert all((d / SHARD_INFO).is_file() for d in folders)
        assert s["bytes"] == disk and s["bytes_per_scene"] == disk / s["scenes"]


def test_the_manifest_and_sidecars_record_each_shards_size_on_disk(
    built: tuple[Path, str],
) -> None:
    root, _ = built
    version = Path(mf.resolve_version(root))
    manifest = mf.read_manifest(version)
    for info in manifest["splits"].values():
        for shard in info["shards"]:
            on_disk = shard_bytes(version, shard["path"])
            assert shard["bytes"] == on_disk
            side = json.loads((version / shard["path"] / SHARD_INFO).read_text())
            assert side["bytes"] == on_disk


def test_both_commands_state_the_definition_in_their_help() -> None:
    want = " ".join(BYTES_PER_SCENE.split())
    for command in ("build-cache", "stats"):
        res = CliRunner().invoke(app, [command, "--help"], terminal_width=200)
        assert res.exit_code == 0, res.output
        text = " ".join(re.sub(r"[│╭╮╰╯─]", " ", res.output).split())
        assert want in text, (command, text)
