"""``ftgn ablate --seeds``: runs per row and seed, intervals, resuming; ``ftgn eval --compare``."""

from __future__ import annotations

import importlib
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from typer.testing import CliRunner

from ftgn.cli.ftgn import app
from ftgn.errors import ConfigError
from ftgn.modeling import ablation
from ftgn.modeling.ablation import RowSpec, load_scores, parse_rows, run_folder
from ftgn.modeling.checkpoints import load_checkpoint, model_from_checkpoint
from ftgn.modeling.evaluate import evaluate
from ftgn.pipeline.cache.builder.driver import build_cache
from ftgn.pipeline.cache.read.split_reader import open_cache
from ftgn.pipeline.config import CacheConfig

TINY = ["--max-steps", "2", "--hidden", "16", "--batch-size", "4", "--workers", "0",
        "--val-max-scenes", "3"]  # fmt: skip


@pytest.fixture(scope="module")
def cache(synth_raw: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("ablate_cache")
    build_cache(synth_raw, synth_raw / "map_files", root, config=CacheConfig(scenes_per_shard=8))
    return root


def ablate(cache: Path, out: Path, *extra: str) -> str:
    res = CliRunner().invoke(app, ["ablate", "--cache", str(cache), "--out", str(out), *TINY,
                                   *extra])  # fmt: skip
    assert res.exit_code == 0, res.output
    return res.output


def test_parse_rows() -> None:
    assert parse_rows("1, 7,7-residual") == [RowSpec(1), RowSpec(7), RowSpec(7, True)]
    assert RowSpec(7, True).name == "7-residual"
    assert RowSpec(7, True).model_overrides() == {"tg_residual": True}
    for bad, match in (("1-residual", "no temporal graph"), ("8", "Table 1 has rows"),
                       ("7,7", "twice"), ("", "no rows"), ("7-res", "Table 1 has rows")):  # fmt: skip
        with pytest.raises(ConfigError, match=match):
            parse_rows(bad)


@pytest.mark.slow  # trains 4 tiny runs, then reruns
def test_seeds_intervals_and_rerun(cache: Path, tmp_path: Path) -> None:
    """Two rows x two seeds: a folder per run, seeds 0 and 1, each row's mean ± sd over seeds,
    the interval of row 7-residual against row 1; the same command again trains nothing."""
    out = tmp_path / "ab"
    text = ablate(cache, out, "--rows", "1,7-residual", "--seeds", "2")
    for spec in (RowSpec(1), RowSpec(7, True)):
        for k in range(2):
            ckpt = load_checkpoint(run_folder(out, spec, k, 2) / "last.pt")
            assert ckpt["train_config"]["seed"] == k and ckpt["step"] == 2
            assert ckpt["model_config"]["tg_residual"] is spec.residual
    results = json.loads((out / "ablation.json").read_text())
    assert results["reference"] == "1" and results["seeds"] == 2 and results["scenes"] == 3
    row7 = results["rows"]["7-residual"]
    assert "vs_reference" not in results["rows"]["1"]
    for metric in ("minADE", "minFDE", "MR", "brier-minFDE"):
        m = row7["metrics"][metric]
        assert m["seeds"] == 2 and m["sd"] >= 0.0
        d = row7["vs_reference"][metric]
        assert d["low"] <= d["high"]
        assert d["difference"] == pytest.approx(
            m["mean"] - results["rows"]["1"]["metrics"][metric]["mean"]
        )
    # The saved per-scene scores are what ftgn eval averages.
    run = run_folder(out, RowSpec(7, True), 1, 2)
    ckpt = load_checkpoint(run / "last.pt")
    version = open_cache(cache, "val").version_id[:16]
    saved = load_scores(run, ablation.scores_key(ckpt["params_hash"], f"{version}/val", 3))
    assert saved is not None
    model = model_from_checkpoint(ckpt).eval()
    want = evaluate(model, open_cache(cache, "val"), max_scenes=3)
    assert float(np.mean(saved[1]["minFDE"])) == pytest.approx(want["minFDE"], rel=1e-12)
    assert "difference from row 1" in text and "± " in text
    again = ablate(cache, out, "--rows", "1,7-residual", "--seeds", "2")
    assert again.count("(done)") == 4 and "step 1" not in again
    assert json.loads((out / "ablation.json").read_text())["rows"] == results["rows"]
    # Another recipe in the same folder is refused, not mixed in.
    res = CliRunner().invoke(app, ["ablate", "--cache", str(cache), "--out", str(out),
                                   "--rows", "1", "--seeds", "2", *TINY, "--hidden", "8"])  # fmt: skip
    assert res.exit_code == 2 and "another recipe" in res.output


@pytest.mark.slow  # trains a tiny run twice
def test_interrupted_run_resumes_bit_for_bit(cache: Path, tmp_path: Path,
                                             monkeypatch: pytest.MonkeyPatch) -> None:  # fmt: skip
    """A run stopped after its first step (a checkpoint every step) is resumed by the rerun,
    and ends with the same weights as a run that was never stopped."""
    ablate_cli = importlib.import_module("ftgn.cli.ftgn.ablate")
    real_train = ablate_cli.train

    def stopped(**kwargs: Any) -> Any:
        def hook(_model: object, step: int) -> None:
            if step == 2:  # after step 1's checkpoint, before step 2's
                raise KeyboardInterrupt

        return real_train(**kwargs, on_step_hook=hook)

    monkeypatch.setattr(ablate_cli, "train", stopped)
    out = tmp_path / "cut"
    res = CliRunner().invoke(app, ["ablate", "--cache", str(cache), "--out", str(out), "--rows",
                                   "7", *TINY, "--config", str(every_step(tmp_path))])  # fmt: skip
    assert res.exit_code != 0
    assert load_checkpoint(out / "row-7" / "last.pt")["step"] == 1
    monkeypatch.setattr(ablate_cli, "train", real_train)
    text = ablate(cache, out, "--rows", "7", "--config", str(every_step(tmp_path)))
    assert "resum" in text.lower() or "step 2" in text
    whole = tmp_path / "whole"
    ablate(cache, whole, "--rows", "7", "--config", str(every_step(tmp_path)))
    got = load_checkpoint(out / "row-7" / "last.pt")
    want = load_checkpoint(whole / "row-7" / "last.pt")
    assert got["step"] == want["step"] == 2
    assert got["params_hash"] == want["params_hash"]


def every_step(folder: Path) -> Path:
    path = folder / "every-step.json"
    path.write_text(json.dumps({"train": {"checkpoint_every": 1, "threads": 1}}))
    return path


@pytest.mark.slow  # trains two tiny runs
def test_eval_compare_prints_the_interval(cache: Path, tmp_path: Path) -> None:
    out = tmp_path / "two"
    ablate(cache, out, "--rows", "1,7")
    a, b = out / "row-1" / "last.pt", out / "row-7" / "last.pt"
    res = CliRunner().invoke(app, ["eval", "--checkpoint", str(a), "--compare", str(b),
                                   "--cache", str(cache), "--split", "val",
                                   "--max-scenes", "3"])  # fmt: skip
    assert res.exit_code == 0, res.output
    assert "95% interval" in res.output and "minFDE₆" in res.output
    single = CliRunner().invoke(app, ["eval", "--checkpoint", str(a), "--cache", str(cache),
                                      "--split", "val", "--max-scenes", "3", "--json"])  # fmt: skip
    both = CliRunner().invoke(app, ["eval", "--checkpoint", str(a), "--compare", str(b),
                                    "--cache", str(cache), "--split", "val", "--max-scenes", "3",
                                    "--json"])  # fmt: skip
    # The compared model's means are the ones eval prints for it alone, bit for bit.
    assert json.loads(both.output)["row-1/last.pt"] == json.loads(single.output)["FTGN"]


@pytest.mark.slow  # trains two tiny runs, then scores them on a second cache
def test_scored_on_another_cache(cache: Path, synth_raw: Path, tmp_path: Path) -> None:
    """--val-cache scores the same runs on another cache's val split (the runs are reused, not
    trained again), into its own results file."""
    other = tmp_path / "other"
    build_cache(synth_raw, synth_raw / "map_files", other, config=CacheConfig(scenes_per_shard=4))
    out = tmp_path / "ab"
    ablate(cache, out, "--rows", "1,7")
    results = tmp_path / "results" / "t.json"
    text = ablate(cache, out, "--rows", "1,7", "--val-cache", str(other), "--results",
                  str(results))  # fmt: skip
    assert text.count("(done)") == 2
    data = json.loads(results.read_text())
    version = open_cache(other, "val").version_id
    assert data["dataset_version"] == version and data["val_cache"] == str(other)
    assert data["train_dataset_version"] == open_cache(cache, "train").version_id
    assert (out / f"ablation-{version[:16]}.json").read_text() == results.read_text()
    assert json.loads((out / "ablation.json").read_text())["dataset_version"] != version
