"""Bitwise-reproducible training (issue #19): the weights after each step depend on the cache
version, the configs, the seed and the thread count only, not on the validation schedule, the
logging or checkpoint interval, resume points or the DataLoader's worker count; ``ftgn repro``
re-runs a run and says so."""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from ftgn.cli.ftgn import app
from ftgn.modeling.hashes import params_hash
from ftgn.modeling.kernel_settings import KernelSetting, kernel_settings, setting_environ
from ftgn.modeling.model import ModelConfig, build_model
from ftgn.modeling.run.log import HASHES, METRICS, read_jsonl, tensorboard_available
from ftgn.modeling.train import TrainConfig, load_checkpoint, train
from ftgn.pipeline.cache.builder.driver import build_cache
from ftgn.pipeline.config import AugmentConfig, CacheConfig

SMALL = ModelConfig(hidden=16)
STEPS = 6
"""An epoch of the synthetic cache's train split is 4 batches of 8: the runs cross an epoch end."""
TC = TrainConfig(epochs=2, batch_size=8, num_workers=0, log_every=1, val_every=9, threads=1,
                 shuffle_buffer=16, max_steps=STEPS)  # fmt: skip


@pytest.fixture(scope="module")
def cache_root(synth_raw: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("cache")
    build_cache(synth_raw, synth_raw / "map_files", root,
                config=CacheConfig(scenes_per_shard=8, augment=AugmentConfig(variants=2)))  # fmt: skip
    return root


def _run(cache_root: Path, run: Path, *, val: bool = False, resume: Path | None = None,
         **changes: object) -> Path:  # fmt: skip
    tc = dataclasses.replace(TC, **changes)  # type: ignore[arg-type]
    train(cache_root=cache_root, split="train", val_split="val" if val else None, run_dir=run,
          model_config=SMALL, train_config=tc, resume=resume)  # fmt: skip
    return run


def _fingerprint(run: Path) -> tuple[str, list[tuple[int, str, str]]]:
    ckpt = load_checkpoint(run / "last.pt")
    assert ckpt["params_hash"] == params_hash(ckpt["model"])
    steps = [(r["step"], r["params"], r["data_order"]) for r in read_jsonl(run / HASHES)]
    assert steps[-1][2] == ckpt["data_order_hash"] and steps[-1][1] == ckpt["params_hash"]
    return ckpt["params_hash"], steps


@pytest.fixture(scope="module")
def base(cache_root: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _run(cache_root, tmp_path_factory.mktemp("base") / "run")


@pytest.fixture(scope="module")
def validated(cache_root: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The same run validated after each epoch and at its stop (steps 4 and 6)."""
    return _run(cache_root, tmp_path_factory.mktemp("runs") / "val", val=True, val_every=1)


@pytest.mark.slow  # trains 6 steps six times
def test_training_is_bitwise_reproducible_under_every_schedule(
    cache_root: Path, base: Path, validated: Path, tmp_path: Path
) -> None:
    want = _fingerprint(base)
    assert [s for s, _, _ in want[1]] == list(range(1, STEPS + 1))
    assert len({h for _, h, _ in want[1]}) == STEPS  # the weights move every step
    variants = {
        "validated every epoch": validated,
        "log every 4": _run(cache_root, tmp_path / "log", log_every=4),
        "checkpoint every step": _run(cache_root, tmp_path / "ckpt", checkpoint_every=1),
        "2 workers": _run(cache_root, tmp_path / "w2", num_workers=2),
    }
    cut = tmp_path / "resumed"
    _run(cache_root, cut, val=True, val_every=1, max_steps=2)  # stops mid-epoch 0, validated
    _run(cache_root, cut, resume=cut / "last.pt", max_steps=5, num_workers=2)  # mid-epoch 1
    variants["resumed mid-epoch twice"] = _run(cache_root, cut, resume=cut / "last.pt")
    for name, run in variants.items():
        assert _fingerprint(run) == want, name
    # the resumed run's logs hold each step once, in order, with its validation
    metrics = read_jsonl(cut / METRICS)
    assert [r["step"] for r in metrics if r["kind"] == "train"] == list(range(1, STEPS + 1))
    assert [r["step"] for r in metrics if r["kind"] == "val"] == [2]


def test_resume_drops_records_past_the_checkpoint(cache_root: Path, tmp_path: Path) -> None:
    """A run cut off after its last checkpoint logged steps it will train again: they go."""
    run = _run(cache_root, tmp_path / "run", max_steps=2)
    for name in (METRICS, HASHES):  # as if steps 3 and 4 were logged and then the run died
        lines = (run / name).read_text().splitlines()
        extra = [json.dumps({**json.loads(lines[-1]), "step": s}) for s in (3, 4)]
        (run / name).write_text("\n".join([*lines, *extra, '{"torn']) + "\n")
    _run(cache_root, run, resume=run / "last.pt", max_steps=3)
    assert [r["step"] for r in read_jsonl(run / HASHES)] == [1, 2, 3]
    assert [r["step"] for r in read_jsonl(run / METRICS)] == [1, 2, 3]


@pytest.mark.slow  # re-runs 3 steps twice
def test_cli_repro_says_identical_or_where_it_diverges(base: Path, tmp_path: Path) -> None:
    runner = CliRunner()
    res = runner.invoke(app, ["repro", str(base), "--steps", "3"])
    assert res.exit_code == 0, res.output
    assert res.output.strip() == "identical (3 steps, 1 threads)"
    tampered = tmp_path / "run"
    tampered.mkdir()
    (tampered / "config.json").write_text((base / "config.json").read_text())
    records = read_jsonl(base / HASHES)
    records[1]["params"], records[1]["tensors"][5] = "0" * 64, "f" * 16
    (tampered / HASHES).write_text("".join(json.dumps(r) + "\n" for r in records))
    res = runner.invoke(app, ["repro", str(tampered), "--steps", "3"])
    name = list(build_model(SMALL).state_dict())[5]
    assert res.exit_code == 1 and f"diverges at step 2: {name}" in res.output, res.output
    res = runner.invoke(app, ["repro", str(base), "--steps", str(STEPS + 1)])
    assert res.exit_code == 2 and f"the run recorded {STEPS} steps" in res.output


# -- watching a run: metrics.jsonl, TensorBoard, plot, runs (issue #13 §3) ---------------------


@pytest.mark.slow  # trains 6 steps with validation (shared with the test above)
def test_metrics_jsonl_has_every_step_and_validation(validated: Path) -> None:
    records = read_jsonl(validated / METRICS)
    steps = [r for r in records if r["kind"] == "train"]
    assert [r["step"] for r in steps] == list(range(1, STEPS + 1))
    assert {"lr", "scenes_per_s", "epoch", "loss/total"} <= set(steps[0])
    assert all(r["lr"] == TC.lr and r["scenes_per_s"] > 0 for r in steps)
    assert [r["epoch"] for r in steps] == [0, 0, 0, 0, 1, 1]
    vals = [r for r in records if r["kind"] == "val"]
    assert [r["step"] for r in vals] == [4, 6]
    history = json.loads((validated / "history.json").read_text())
    assert [{k: v for k, v in r.items() if k != "kind"} for r in vals] == history


@pytest.mark.slow  # trains 6 steps with validation (shared with the test above)
def test_tensorboard_events_when_installed(validated: Path) -> None:
    if not tensorboard_available():
        pytest.skip("tensorboard is not installed (pip install 'ftgn[tensorboard]')")
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = EventAccumulator(str(validated))
    events.Reload()
    tags = events.Tags()["scalars"]
    assert {"train/loss_total", "train/lr", "val/minFDE"} <= set(tags)
    assert [e.step for e in events.Scalars("train/loss_total")] == list(range(1, STEPS + 1))
    assert [e.step for e in events.Scalars("val/minFDE")] == [4, 6]


@pytest.mark.slow  # trains 6 steps with validation (shared with the test above)
def test_cli_plot_and_runs(validated: Path, base: Path, tmp_path: Path) -> None:
    runner = CliRunner()
    out = tmp_path / "curves.png"
    res = runner.invoke(app, ["plot", str(validated), "--out", str(out)])
    assert res.exit_code == 0, res.output
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and out.stat().st_size > 20_000
    res = runner.invoke(app, ["runs", str(validated.parent), "--help"])
    assert res.exit_code == 0
    res = CliRunner().invoke(app, ["runs", str(validated.parent)], env={"COLUMNS": "200"})
    assert res.exit_code == 0, res.output
    row = next(line for line in res.output.splitlines() if line.strip().startswith("val "))
    best = [r for r in read_jsonl(validated / METRICS) if r["kind"] == "val"]
    at = min(best, key=lambda r: r["minFDE"])
    config = json.loads((validated / "config.json").read_text())
    cells = row.split()
    assert cells[:2] == ["val", "7"] and cells[2] == str(config["model"]["hidden"])
    assert cells[3] == f"{config['train']['lr']:g}" and cells[4] == str(
        config["train"]["batch_size"]
    )
    assert cells[5:9] == ["fp32", str(STEPS), f"{at['minFDE']:.3f}", str(at["step"])]
    assert cells[9] == config["dataset_version"][:12] and len(cells) == 13  # a date and a time
    narrow = CliRunner().invoke(app, ["runs", str(validated.parent)], env={"COLUMNS": "80"})
    assert max(len(line) for line in narrow.output.splitlines()) <= 80
    assert "val " in narrow.output and config["dataset_version"][:8] in narrow.output


# -- the demo: a fixed number of steps, the same table every time (issue #13 §4) ------------

ROOT = Path(__file__).resolve().parents[1]
DEMO_GOLDEN = ROOT / "tests" / "data" / "golden" / "demo_small.json"
"""What the small demo prints (``FTGN_UPDATE_GOLDEN=1 pytest -k demo_table`` rewrites it)."""


def test_demo_trains_steps_not_minutes() -> None:
    """The demo's model must not depend on the machine's speed: steps and threads, no clock."""
    cfg = json.loads((ROOT / "configs" / "demo.json").read_text())
    assert cfg["model"]["tg_residual"] is True
    assert cfg["train"]["max_steps"] >= 100 and cfg["train"]["threads"] >= 1
    assert cfg["train"]["precision"] == "fp64"  # the same table on every CPU kind
    assert "max_minutes" not in cfg["train"]
    recipe = (ROOT / "Makefile").read_text().split("\ndemo:", 1)[1].split("\n\n", 1)[0]
    assert "--config configs/demo.json" in recipe and "--max-minutes" not in recipe


@pytest.mark.slow  # trains 3 steps and evaluates, twice
def test_demo_table_is_the_same_twice(cache_root: Path, tmp_path: Path) -> None:
    """The demo's code path (ftgn train --config, then ftgn eval) on a small version of its
    config: the printed table is the same to the last digit."""
    cfg = json.loads((ROOT / "configs" / "demo.json").read_text())
    cfg["model"]["hidden"] = 16
    cfg["train"].update(max_steps=3, batch_size=8)
    small = tmp_path / "demo-small.json"
    small.write_text(json.dumps(cfg))
    runner, tables, hashes = CliRunner(), [], []
    for name in ("a", "b"):
        run = tmp_path / name
        res = runner.invoke(app, ["train", "--cache", str(cache_root), "--out", str(run),
                                  "--config", str(small), "--val-max-scenes", "8",
                                  "--workers", "0", "--overwrite"])  # fmt: skip
        assert res.exit_code == 0, res.output
        res = runner.invoke(app, ["eval", "--checkpoint", str(run / "last.pt"),
                                  "--cache", str(cache_root), "--split", "val"])  # fmt: skip
        assert res.exit_code == 0, res.output
        tables.append(res.output)
        hashes.append(load_checkpoint(run / "last.pt")["params_hash"])
    assert "FTGN" in tables[0] and "constant velocity" in tables[0]
    assert tables[0] == tables[1] and hashes[0] == hashes[1]
    res = runner.invoke(app, ["eval", "--checkpoint", str(tmp_path / "a" / "last.pt"),
                              "--cache", str(cache_root), "--split", "val", "--json"])  # fmt: skip
    assert res.exit_code == 0, res.output
    got = json.loads(res.output)
    if os.environ.get("FTGN_UPDATE_GOLDEN"):
        DEMO_GOLDEN.write_text(json.dumps(got, indent=1, sort_keys=True) + "\n")
    want = json.loads(DEMO_GOLDEN.read_text())
    # The expected numbers, as the README prints the full demo's: the demo trains in float64, so
    # any CPU kind's rounding stays near 1e-12 of them (float32 moved them by up to ~5%).
    assert set(got) == set(want)
    for model, metrics in want.items():
        assert got[model] == pytest.approx(metrics, rel=1e-9, abs=1e-9), model


@pytest.mark.slow  # the small demo again in a child process per setting (~12 s each)
@pytest.mark.parametrize("setting", kernel_settings()[1:], ids=lambda s: s.name)
def test_demo_table_under_every_kernel_setting(setting: KernelSetting) -> None:
    """The small demo's numbers (float64 training) are the golden ones to 1e-9 under each kernel
    setting: as on a CPU kind whose kernels sum in another order (float32 moved them by 1e-7
    after 3 steps, and by ~5% after make demo's 200)."""
    env = {k: v for k, v in setting_environ(setting, dict(os.environ)).items()
           if k != "FTGN_UPDATE_GOLDEN"}  # fmt: skip
    res = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-k",
         "test_demo_table_is_the_same_twice", str(Path(__file__))],
        env=env, capture_output=True, text=True, cwd=ROOT,
    )  # fmt: skip
    assert res.returncode == 0, f"{setting.name} {setting.env}:\n{res.stdout[-3000:]}{res.stderr}"
    assert "1 passed" in res.stdout, res.stdout[-500:]
