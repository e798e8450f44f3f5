"""Training loop, checkpoints, resume, evaluation and the ftgn CLI on a tiny synthetic cache."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any, cast

import h5py
import pytest
import torch
from typer.testing import CliRunner

from ftgn.cli.ftgn import app
from ftgn.cli.ftgn.config_files import build_configs, replace
from ftgn.errors import ConfigError, VersionMismatchError
from ftgn.modeling.model import FTGN, TABLE1_ROWS, ModelConfig
from ftgn.modeling.model.layers import MLPBlock
from ftgn.modeling.progress import Reporter, StepInfo
from ftgn.modeling.steps import SceneSteps
from ftgn.modeling.train import TrainConfig, TrainResult, load_checkpoint, train
from ftgn.pipeline.cache.builder.driver import build_cache
from ftgn.pipeline.cache.read.split_reader import open_cache
from ftgn.pipeline.config import AugmentConfig, CacheConfig

SMALL = ModelConfig(hidden=32)
TC = TrainConfig(epochs=2, batch_size=8, num_workers=0, log_every=1, val_every=1, threads=1)


@pytest.fixture(scope="module")
def cache_root(synth_raw: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("cache")
    build_cache(synth_raw, synth_raw / "map_files", root,
                config=CacheConfig(scenes_per_shard=8, augment=AugmentConfig(variants=2)))  # fmt: skip
    return root


@pytest.fixture(scope="module")
def other_version(tiny_root: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A cache of another dataset version (the tiny fixture's scenes)."""
    root = tmp_path_factory.mktemp("other")
    build_cache(tiny_root, tiny_root / "map_files", root, config=CacheConfig())
    return root


def _train(cache_root: Path, run: Path, **kw: Any) -> TrainResult:
    return train(cache_root=cache_root, split="train", val_split="val", run_dir=run,
                 model_config=SMALL, train_config=kw.pop("tc", TC), **kw)  # fmt: skip


def test_checkpoint_describes_itself(cache_root: Path, tmp_path: Path) -> None:
    result = _train(cache_root, tmp_path / "run", tc=TrainConfig(**{**TC.__dict__, "max_steps": 3}))
    assert result.step == 3 and not result.finished
    ckpt = load_checkpoint(tmp_path / "run" / "last.pt")
    assert ckpt["model_config"]["hidden"] == 32 and ckpt["train_config"]["batch_size"] == 8
    assert ckpt["step"] == 3 and ckpt["epoch"] == 0
    assert ckpt["data_state"]["consumed"] == 24
    assert len(ckpt["dataset_version"]) == 64
    assert ckpt["history"] and "minFDE" in ckpt["history"][-1]


@pytest.mark.slow  # trains 2 epochs, twice
def test_resume_continues_the_same_run(cache_root: Path, tmp_path: Path) -> None:
    straight = _train(cache_root, tmp_path / "a")
    assert straight.finished and straight.epoch == 2
    first = _train(cache_root, tmp_path / "b", tc=TrainConfig(**{**TC.__dict__, "max_steps": 5}))
    assert first.step == 5
    resumed = _train(cache_root, tmp_path / "b", resume=tmp_path / "b" / "last.pt")
    assert resumed.step == straight.step and resumed.finished
    a = load_checkpoint(tmp_path / "a" / "last.pt")["model"]
    b = load_checkpoint(tmp_path / "b" / "last.pt")["model"]
    for k in a:  # bit for bit (issue #19; tests/test_repro.py covers every schedule)
        assert torch.equal(a[k], b[k]), k


def test_recomputing_the_memory_trains_the_same_weights(cache_root: Path, tmp_path: Path) -> None:
    held = TrainConfig(**{**TC.__dict__, "max_steps": 3, "val_every": 9})
    _train(cache_root, tmp_path / "held", tc=held)
    _train(cache_root, tmp_path / "recomputed", tc=replace(held, recompute_memory=True))
    a = load_checkpoint(tmp_path / "held" / "last.pt")
    b = load_checkpoint(tmp_path / "recomputed" / "last.pt")
    assert b["train_config"]["recompute_memory"] and not a["train_config"]["recompute_memory"]
    for k in a["model"]:
        assert torch.equal(a["model"][k], b["model"][k]), k


def test_refuses_other_dataset_version(
    cache_root: Path, tmp_path: Path, other_version: Path
) -> None:
    _train(cache_root, tmp_path / "run", tc=TrainConfig(**{**TC.__dict__, "max_steps": 1}))
    other = other_version
    with pytest.raises(VersionMismatchError, match="allow-other-version"):
        train(cache_root=other, split="train", val_split=None, run_dir=tmp_path / "run",
              model_config=SMALL, train_config=TC, resume=tmp_path / "run" / "last.pt")  # fmt: skip
    # Allowed: the weights go on, the data at the next epoch boundary (the saved position is one
    # of the other version's epoch order).
    result = train(cache_root=other, split="train", val_split=None, run_dir=tmp_path / "run",
                   model_config=SMALL, train_config=TC, resume=tmp_path / "run" / "last.pt",
                   allow_other_version=True)  # fmt: skip
    other_steps = -(-len(open_cache(other, "train")) // TC.batch_size)
    assert result.finished and result.epoch == 2 and result.step == 1 + other_steps
    ckpt = load_checkpoint(tmp_path / "run" / "last.pt")
    assert ckpt["dataset_version"] == open_cache(other, "train").version_id


@pytest.fixture(scope="module")
def one_step(cache_root: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The checkpoint of a one-step run (read only)."""
    run = tmp_path_factory.mktemp("one_step")
    _train(cache_root, run, tc=TrainConfig(**{**TC.__dict__, "max_steps": 1, "val_every": 9}))
    return run / "last.pt"


@pytest.mark.parametrize(
    "command",
    [["eval", "--split", "train"], ["predict", "--split", "test", "--out", "{tmp}/p.h5"],
     ["render", "--split", "train", "--scene", "0", "--out", "{tmp}/p.png"],
     ["info", "--split", "train", "--max-scenes", "2"]],
    ids=["eval", "predict", "render", "info"],
)  # fmt: skip
def test_commands_refuse_another_version_alike(
    one_step: Path, other_version: Path, tmp_path: Path, command: list[str]
) -> None:
    """One check, one flag: every command that pairs a checkpoint with a cache."""
    args = [command[0], "--checkpoint", str(one_step), "--cache", str(other_version),
            *(a.format(tmp=tmp_path) for a in command[1:])]  # fmt: skip
    res = CliRunner().invoke(app, args)
    assert res.exit_code == 1 and "pass --allow-other-version to use it anyway" in res.output
    res = CliRunner().invoke(app, [*args, "--allow-other-version"])
    assert res.exit_code == 0, res.output


def test_model_steps_come_from_the_cache_unless_the_file_sets_them(tmp_path: Path) -> None:
    av2 = SceneSteps(obs_steps=50, future_steps=60)
    model, _ = build_configs(None, row=7, steps=av2)
    assert (model.obs_steps, model.future_steps) == (50, 60) and model == replace(
        TABLE1_ROWS[7], obs_steps=50, future_steps=60
    )
    path = tmp_path / "c.json"
    path.write_text(json.dumps({"model": {"future_steps": 30}}))
    model, _ = build_configs(path, steps=av2)
    assert (model.obs_steps, model.future_steps) == (50, 30)
    assert build_configs(None)[0] == ModelConfig()


@pytest.mark.slow  # trains 2 epochs, twice
def test_log_lines_are_means_of_their_steps(cache_root: Path, tmp_path: Path) -> None:
    """Each log line is the mean of the steps since the previous one, also across epoch ends."""

    class Logged(Reporter):
        def __init__(self) -> None:
            self.lines: list[StepInfo] = []

        def on_step(self, info: StepInfo) -> None:
            self.lines.append(info)

    every, each = Logged(), Logged()
    _train(cache_root, tmp_path / "a", tc=TrainConfig(**{**TC.__dict__, "val_every": 9}),
           reporter=each)  # fmt: skip
    _train(cache_root, tmp_path / "b", reporter=every,
           tc=TrainConfig(**{**TC.__dict__, "val_every": 9, "log_every": 3}))  # fmt: skip
    steps = [line.losses["total"] for line in each.lines]
    assert [line.step for line in each.lines] == list(range(1, len(steps) + 1))
    assert len(steps) % 3 and len(steps) // 2 % 3  # the last line and an epoch end are partial
    ends = [line.step for line in every.lines]
    assert ends == [*range(3, len(steps) + 1, 3), len(steps)]
    for start, line in zip([0, *ends], every.lines, strict=False):
        want = sum(steps[start : line.step]) / (line.step - start)
        assert line.losses["total"] == pytest.approx(want, rel=1e-6)
        assert line.scenes_per_s > 0


def test_bf16_autocast_trains_fp32_weights(cache_root: Path, tmp_path: Path) -> None:
    dtypes: list[torch.dtype] = []

    def watch(model: FTGN, step: int) -> None:
        if step == 1:  # from step 2 on, record what a linear computes in (training only;
            # validation runs in fp32)
            cast(MLPBlock, model.vectornet.subgraph.layers[1]).linear.register_forward_hook(
                lambda mod, args, out: dtypes.append(out.dtype) if mod.training else None
            )

    tc = TrainConfig(**{**TC.__dict__, "max_steps": 3, "precision": "bf16"})
    result = _train(cache_root, tmp_path / "run", tc=tc, on_step_hook=watch)
    assert result.step == 3 and dtypes and set(dtypes) == {torch.bfloat16}
    ckpt = load_checkpoint(tmp_path / "run" / "last.pt")
    assert ckpt["train_config"]["precision"] == "bf16"
    assert all(v.dtype == torch.float32 for v in ckpt["model"].values() if v.is_floating_point())
    assert all(torch.isfinite(v).all() for v in ckpt["model"].values() if v.is_floating_point())
    with pytest.raises(ConfigError, match="precision"):
        TrainConfig(precision="fp16")  # type: ignore[arg-type]


def test_cli_train_eval_predict_render(cache_root: Path, tmp_path: Path) -> None:
    runner = CliRunner()
    run = tmp_path / "run"
    res = runner.invoke(app, ["train", "--cache", str(cache_root), "--out", str(run), "--hidden", "32",
                              "--batch-size", "8", "--max-steps", "2", "--workers", "0"])  # fmt: skip
    assert res.exit_code == 0, res.output
    res = runner.invoke(
        app, ["eval", "--checkpoint", str(run / "last.pt"), "--cache", str(cache_root), "--json"]
    )
    assert res.exit_code == 0, res.output
    scores = json.loads(res.stdout)
    res = runner.invoke(app, ["eval", "--checkpoint", str(run / "last.pt"), "--cache", str(cache_root),
                              "--split", "test"])  # fmt: skip
    assert res.exit_code == 2 and "split 'test' has no ground truth" in res.output
    assert set(scores) == {"FTGN", "constant velocity (K=1)"}
    assert {"minADE", "minFDE", "MR", "brier-minFDE"} <= set(scores["FTGN"])
    out = tmp_path / "preds.h5"
    res = runner.invoke(app, ["predict", "--checkpoint", str(run / "last.pt"), "--cache", str(cache_root),
                              "--split", "test", "--out", str(out)])  # fmt: skip
    assert res.exit_code == 0, res.output
    with h5py.File(out) as f:
        rows = f["argoverse_forecasting"][...]
    assert rows.shape[1] == 4 and rows.shape[0] % (6 * 30) == 0
    png = tmp_path / "pred.png"
    res = runner.invoke(app, ["render", "--checkpoint", str(run / "last.pt"), "--cache", str(cache_root),
                              "--scene", "0", "--out", str(png)])  # fmt: skip
    assert res.exit_code == 0, res.output
    assert png.stat().st_size > 10_000
    res = runner.invoke(app, ["render", "--checkpoint", str(run / "last.pt"), "--cache", str(cache_root),
                              "--scene", "no-such-scene", "--out", str(png)])  # fmt: skip
    assert res.exit_code == 2 and "no scene with id 'no-such-scene'" in res.output
    res = runner.invoke(app, ["info", "--checkpoint", str(run / "last.pt"), "--cache", str(cache_root),
                              "--max-scenes", "4"])  # fmt: skip
    assert res.exit_code == 0, res.output
    assert "X^VN" in res.output and "s=10" in res.output and "s=11" not in res.output
    res = runner.invoke(app, ["info", "--cache", str(cache_root)])
    assert res.exit_code != 0 and "--cache needs --checkpoint" in res.output


def test_cli_errors_are_one_line(tmp_path: Path) -> None:
    res = CliRunner().invoke(
        app, ["eval", "--checkpoint", str(tmp_path / "missing.pt"), "--cache", str(tmp_path)]
    )
    assert res.exit_code == 2
    assert "checkpoint not found" in res.output


@pytest.mark.slow  # starts the installed entry points as subprocesses
def test_installed_entry_points_run() -> None:
    bin_dir = Path(sys.executable).parent
    for exe, text in (("ftgn", "1,859,587"), ("ftgn-prep", "build-cache")):
        args = [str(bin_dir / exe), "info"] if exe == "ftgn" else [str(bin_dir / exe), "--help"]
        res = subprocess.run(args, capture_output=True, text=True, timeout=120)
        assert res.returncode == 0, res.stderr
        assert text in res.stdout
