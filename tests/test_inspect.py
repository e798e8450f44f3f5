"""``inspect``: a good file is summarized; a bad one fails with build-cache's quarantine reason."""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import cast

import pytest
import typer
from av2_sample import sample_dir
from typer.testing import CliRunner

from ftgn.cli.prep.inspect import detect_split, inspect
from ftgn.pipeline.cache.builder.driver import build_cache
from ftgn.pipeline.cache.store import manifest as mf
from ftgn.pipeline.config import CacheConfig

runner = CliRunner()


def app() -> typer.Typer:
    a = typer.Typer()
    a.command("inspect")(inspect)
    a.command("other")(lambda: None)  # keep "inspect" a subcommand
    return a


def test_summary_of_a_good_file(synth_raw: Path) -> None:
    csv = sorted((synth_raw / "train" / "data").glob("*.csv"))[0]
    r = runner.invoke(app(), ["inspect", str(csv)])
    assert r.exit_code == 0, r.output
    for text in (csv.stem, "train", "kept agents", "lanes", "vectors", "AGENT speed", "m/s",
                 "temporal edges per observed frame", "agent–lane", "AGENT future"):  # fmt: skip
        assert text in r.output, text


def test_test_split_has_no_future(synth_raw: Path) -> None:
    csv = sorted((synth_raw / "test_obs" / "data").glob("*.csv"))[0]
    r = runner.invoke(app(), ["inspect", str(csv)])
    assert r.exit_code == 0, r.output
    assert "test" in r.output and "AGENT future" not in r.output


@pytest.mark.parametrize(
    ("parts", "split"),
    [(("train", "data"), "train"), (("val", "data"), "val"), (("test_obs", "data"), "test"),
     (("elsewhere",), "val")],
    ids=["train", "val", "test_obs", "default"],
)  # fmt: skip
def test_detect_split(tmp_path: Path, parts: tuple[str, ...], split: str) -> None:
    assert detect_split(tmp_path.joinpath(*parts, "1.csv")) == split


def test_too_short_file_fails_with_its_quarantine_reason(
    shared_data: Path, synth_raw: Path, tmp_path: Path
) -> None:
    raw = Path(shutil.copytree(synth_raw, tmp_path / "raw"))
    bad = raw / "val" / "data" / "0.csv"  # sorts first, so its shard keeps good files too
    shutil.copy(shared_data / "av1" / "too_short_0.csv", bad)
    root = tmp_path / "cache"
    build_cache(raw, raw / "map_files", root, splits=["val"], workers=1, config=CacheConfig())
    version = cast(Path, mf.resolve_version(root))  # a local cache: a Path
    (entry,) = json.loads((version / mf.MANIFEST).read_text())["quarantine"]
    r = runner.invoke(app(), ["inspect", str(bad)])
    assert r.exit_code == 1
    assert r.output.strip() == f"error: {entry['reason']}"
    assert "2 distinct timestamps" in r.output


def test_shared_too_short_file(shared_data: Path) -> None:
    r = runner.invoke(app(), ["inspect", str(shared_data / "av1" / "too_short_0.csv")])
    assert r.exit_code == 1
    assert "too_short_0.csv" in r.output and "2 distinct timestamps; expected 50" in r.output


def test_missing_maps_is_a_config_error(synth_raw: Path, tmp_path: Path) -> None:
    csv = shutil.copy(sorted((synth_raw / "val" / "data").glob("*.csv"))[0], tmp_path)
    r = runner.invoke(app(), ["inspect", str(csv)])
    assert r.exit_code == 2 and "pass --maps" in r.output
    r = runner.invoke(app(), ["inspect", str(csv), "--maps", str(synth_raw / "map_files")])
    assert r.exit_code == 0, r.output


def test_av2_scenario(shared_data: Path, tmp_path: Path) -> None:
    scenario = sample_dir(shared_data)
    parquet = next(scenario.glob("scenario_*.parquet"))
    png = tmp_path / "scene.png"
    r = runner.invoke(app(), ["inspect", str(parquet), "--split", "val", "--png", str(png)])
    assert r.exit_code == 0, r.output
    for text in (scenario.name, "val", "kept agents", "50 observed frames", "in 60 steps"):
        assert text in r.output, text
    assert png.stat().st_size > 10_000
    lone = tmp_path / parquet.name  # without its log_map_archive_*.json beside it
    shutil.copy(parquet, lone)
    r = runner.invoke(app(), ["inspect", str(lone)])
    assert r.exit_code == 1 and "log_map_archive_" in r.output and str(tmp_path) in r.output
