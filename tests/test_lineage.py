"""Views and lineage from the command line: ``view``, ``versions --tree``, ``diff``; training and
evaluating on a view; a view read from a URL."""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any, cast

import fsspec
import h5py
import polars as pl
import pytest
import torch
from typer.testing import CliRunner

from ftgn.cli.ftgn import app as ftgn_app
from ftgn.cli.prep import app
from ftgn.pipeline.cache.builder.driver import build_cache
from ftgn.pipeline.cache.index.scene_index import scene_index
from ftgn.pipeline.cache.read.split_reader import open_cache
from ftgn.pipeline.cache.store import manifest as mf
from ftgn.pipeline.cache.summary.lineage import diff_versions, version_tree
from ftgn.pipeline.cache.summary.stats import cache_stats
from ftgn.pipeline.config import CacheConfig

CFG = CacheConfig(scenes_per_shard=8)


@pytest.fixture(scope="module")
def root(synth_raw: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("lineage") / "cache"
    build_cache(synth_raw, synth_raw / "map_files", out, workers=1, config=CFG)
    return out


def prep(*args: str) -> tuple[int, str]:
    res = CliRunner().invoke(app, list(args))
    return res.exit_code, res.output


def test_cli_view_tree_and_diff(root: Path) -> None:
    code, out = prep("view", "--cache", str(root), "--name", "trainval", "--merge", "train,val",
                     "--as", "trainval")  # fmt: skip
    assert code == 0 and "no shard copied" in out, out
    code, out = prep("view", "--cache", str(root / "trainval"), "--name", "debug", "--sample",
                     "0.5", "--seed", "3", "--json")  # fmt: skip
    assert code == 0, out
    made = json.loads(out)
    assert made["splits"]["trainval"] > 0 and not made["up_to_date"]
    code, out = prep("versions", "--cache", str(root), "--tree")
    assert code == 0, out
    lines = out.splitlines()
    version = cast(Path, mf.resolve_version(root))  # a local cache: a Path
    depth = {n: next(i for i, line in enumerate(lines) if f" {n} " in f" {line} ")
             for n in (version.name, "trainval", "debug")}  # fmt: skip
    assert depth[version.name] < depth["trainval"] < depth["debug"]
    assert "*LATEST" in lines[depth[version.name]]
    tree = version_tree(root)
    assert [t.name for t in tree] == [version.name]
    assert [c.name for c in tree[0].children] == ["trainval"]
    assert [c.name for c in tree[0].children[0].children] == ["debug"]
    assert tree[0].children[0].bytes < 100_000 < tree[0].bytes
    code, out = prep("diff", "--cache", str(root), "trainval", "debug", "--json")
    assert code == 0, out
    d = json.loads(out)
    kept = len(open_cache(root / "debug", "trainval"))
    assert d["scenes"]["trainval"]["a"] == 36 and d["scenes"]["trainval"]["b"] == kept
    assert (
        len(d["scenes"]["trainval"]["removed"]) == 36 - kept
        and not d["scenes"]["trainval"]["added"]
    )
    assert {f["field"] for f in d["fields"]} == {"spec.merge", "spec.merge_as",
                                                 "spec.sample_fraction", "spec.sample_seed"}  # fmt: skip
    assert d["b"]["parents"] == ["trainval"] and not d["same_version"]
    code, out = prep("diff", "--cache", str(root), version.name, "debug")
    assert code == 0 and "scenes per split" in out and "spec.sample_fraction" in out, out
    code, out = prep("diff", "--cache", str(root), version.name, "nope")
    assert code == 2 and "no version or view named 'nope'" in out


def test_diff_of_two_builds_names_changed_inputs_and_config(
    synth_raw: Path, tmp_path: Path
) -> None:
    raw = Path(shutil.copytree(synth_raw, tmp_path / "raw"))
    cache = tmp_path / "cache"
    a = build_cache(raw, raw / "map_files", cache, workers=1, config=CFG)
    files = sorted((raw / "train" / "data").glob("*.csv"))
    edited, removed = files[0], files[1]
    text = edited.read_text().splitlines()
    cells = text[1].split(",")
    cells[3] = f"{float(cells[3]) + 0.01:.4f}"  # move one observed point by 1 cm
    edited.write_text("\n".join([text[0], ",".join(cells), *text[2:]]) + "\n")
    removed.unlink()
    shutil.copy(raw / "val" / "data" / next(iter(sorted(p.name for p in (raw / "val" / "data").iterdir()))),
                raw / "train" / "data" / "9999.csv")  # fmt: skip
    b = build_cache(raw, raw / "map_files", cache, workers=1,
                    config=CacheConfig(scenes_per_shard=8, compression_level=3))  # fmt: skip
    d = diff_versions(cache, a.version_root.name, b.version_root.name)
    assert d["inputs"]["changed"] == [f"train/data/{edited.name}"]
    assert d["inputs"]["removed"] == [f"train/data/{removed.name}"]
    assert d["inputs"]["added"] == ["train/data/9999.csv"]
    assert d["scenes"]["train"]["added"] == ["9999"] and d["scenes"]["train"]["removed"] == [
        removed.stem
    ]
    assert d["scenes"]["val"] == {"a": 4, "b": 4, "added": [], "removed": []}
    assert [f["field"] for f in d["fields"]] == ["config.compression_level"]
    assert d["maps"] == {"added": [], "removed": [], "changed": []}


def test_train_and_eval_on_a_view(root: Path, tmp_path: Path) -> None:
    code, out = prep("view", "--cache", str(root), "--name", "pit", "--where", "city = 'PIT'")
    assert code == 0, out
    runner = CliRunner()
    run = tmp_path / "run"
    res = runner.invoke(ftgn_app, ["train", "--cache", str(root / "pit"), "--out", str(run),
                                   "--hidden", "32", "--batch-size", "4", "--max-steps", "2",
                                   "--workers", "0", "--val-max-scenes", "4"])  # fmt: skip
    assert res.exit_code == 0, res.output
    ckpt = torch.load(run / "last.pt", weights_only=True)
    assert ckpt["dataset_version"] == mf.read_manifest(root / "pit")["version_id"]
    res = runner.invoke(ftgn_app, ["eval", "--checkpoint", str(run / "last.pt"), "--cache",
                                   str(root / "pit"), "--split", "val", "--json"])  # fmt: skip
    assert res.exit_code == 0, res.output
    assert "FTGN" in json.loads(res.stdout)
    res = runner.invoke(ftgn_app, ["eval", "--checkpoint", str(run / "last.pt"), "--cache",
                                   str(root), "--split", "val"])  # fmt: skip
    assert res.exit_code == 1 and "allow-other-version" in res.output  # a view is its own version


def test_leaderboard_recipe(root: Path, tmp_path: Path) -> None:
    """The README's commands: merge train and val, train on it without validation, predict test."""
    code, out = prep("view", "--cache", str(root), "--name", "trainval", "--merge", "train,val",
                     "--as", "trainval")  # fmt: skip
    assert code == 0, out
    runner, run = CliRunner(), tmp_path / "run"
    res = runner.invoke(ftgn_app, ["train", "--cache", str(root / "trainval"), "--split", "trainval",
                                   "--val-split", "", "--out", str(run), "--hidden", "32",
                                   "--batch-size", "8", "--max-steps", "2", "--workers", "0"])  # fmt: skip
    assert res.exit_code == 0, res.output
    preds = tmp_path / "preds.h5"
    res = runner.invoke(ftgn_app, ["predict", "--checkpoint", str(run / "last.pt"), "--cache",
                                   str(root / "trainval"), "--split", "test", "--out", str(preds)])  # fmt: skip
    assert res.exit_code == 0, res.output
    with h5py.File(preds) as f:
        assert f["argoverse_forecasting"].shape[0] == 4 * 6 * 30  # the 4 test scenes, K = 6


def test_readme_python_example_runs(root: Path, tmp_path: Path) -> None:
    """The docs' Python example of the index and views (docs/concepts.md) runs as written."""
    readme = (Path(__file__).parents[1] / "docs" / "concepts.md").read_text()
    block = readme.split("- From Python, with polars:\n\n```python\n", 1)[1].split("```", 1)[0]
    copy = Path(shutil.copytree(root, tmp_path / "cache"))
    names: dict[str, Any] = {}
    exec(compile(block.replace('"ROOT', f'"{copy}'), "README", "exec"), names)
    assert len(names["trainval"]) == 36
    assert (
        names["turning"].height
        == scene_index(copy).filter(pl.col("agent_turns") & (pl.col("city") == "PIT")).height
    )


def test_a_view_reads_from_a_url(root: Path) -> None:
    code, out = prep("view", "--cache", str(root), "--name", "half", "--sample", "0.5")
    assert code == 0, out
    fs = fsspec.filesystem("memory")
    version = cast(Path, mf.resolve_version(root))  # a local cache: a Path
    fs.put(str(version), f"/views-bucket/cache/{version.name}", recursive=True)
    fs.put(str(root / "half"), "/views-bucket/cache/half", recursive=True)
    try:
        url = "memory:///views-bucket/cache/half"
        for split in ("train", "val"):
            assert [s.scene_id for s in open_cache(url, split)] == [
                s.scene_id for s in open_cache(root / "half", split)
            ]
        assert cache_stats(url)["splits"] == cache_stats(root / "half")["splits"]
        code, out = prep("verify", "--cache", url)
        assert code == 0, out
        fs.rm("/views-bucket/cache/" + version.name, recursive=True)
        code, out = prep("stats", "--cache", url)
        assert code == 1 and "which is missing" in out
    finally:
        fs.rm("/views-bucket", recursive=True)
