"""``ftgn train --init-from`` (the paper's two-stage recipe, FTGN_SPEC §3.4): shape-checked, never
partial, reported per tensor, recorded in the run, never re-applied on resume."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest
import torch
from typer.testing import CliRunner

from ftgn.cli.ftgn import app
from ftgn.errors import CheckpointError, ConfigError
from ftgn.modeling.init_from import InitPlan, file_sha256, parse_modules, plan_init
from ftgn.modeling.model import ModelConfig, build_model
from ftgn.modeling.train import TrainConfig, load_checkpoint, train
from ftgn.pipeline.cache.builder.driver import build_cache
from ftgn.pipeline.config import CacheConfig

ROW1, ROW7 = ModelConfig.table1_row(1), ModelConfig.table1_row(7)
H = 16
TC = TrainConfig(batch_size=4, num_workers=0, threads=1, max_steps=1)


def _source(config: ModelConfig, seed: int) -> dict[str, Any]:
    torch.manual_seed(seed)
    return {"model": build_model(config).state_dict(), "step": 7, "dataset_version": "v"}


def _saved(tmp_path: Path, name: str, ckpt: dict[str, Any]) -> Path:
    path = tmp_path / name
    torch.save(ckpt, path)
    return path


def test_vectornet_of_row_1_initializes_row_7(tmp_path: Path) -> None:
    source = _source(ROW1, seed=1)
    path = _saved(tmp_path, "row1.pt", source)
    torch.manual_seed(2)
    target = build_model(ROW7)
    before = {k: v.clone() for k, v in target.state_dict().items()}
    plan = plan_init(source, path, target, ("vectornet",))
    vn = [k for k in before if k.startswith("vectornet.")]
    assert sorted(plan.tensors) == sorted(vn) and len(vn) == 24
    assert plan.record["sha256"] == file_sha256(path) and plan.record["modules"] == ["vectornet"]
    assert plan.record["parameters"] == sum(before[k].numel() for k in vn)
    plan.apply(target)
    after = target.state_dict()
    assert all(torch.equal(after[k], source["model"][k]) for k in vn)
    assert all(torch.equal(after[k], before[k]) for k in before if k not in vn)
    report = plan.report()
    assert [t["name"] for t in report["initialized"]] == vn
    assert len(report["untouched"]) == len(before) - 24


def test_never_partial(tmp_path: Path) -> None:
    path = tmp_path / "src.pt"
    path.write_bytes(b"x")
    target = build_model(ROW7)
    src = _source(ROW1, seed=1)
    del src["model"]["vectornet.subgraph.layers.1.norm.bias"]
    with pytest.raises(
        CheckpointError, match=r"1 tensor\(s\) missing: vectornet.subgraph.layers.1.norm.bias"
    ):
        plan_init(src, path, target, ("vectornet",))
    src = _source(ROW1, seed=1)
    src["model"]["vectornet.extra.weight"] = torch.zeros(2)
    with pytest.raises(CheckpointError, match=r"the model lacks: vectornet.extra.weight"):
        plan_init(src, path, target, ("vectornet",))
    with pytest.raises(
        CheckpointError,
        match=r"of another shape: vectornet.subgraph.layers.0.linear.weight \(8, 128\) \(model \(64, 128\)\)",
    ):
        plan_init(_source(ModelConfig(hidden=H), seed=1), path, target, ("vectornet",))
    with pytest.raises(
        CheckpointError, match=r"missing: head.map_proposer.*the model lacks: head.decoder"
    ):
        plan_init(_source(ROW1, seed=1), path, target, ("head",))  # row 1's regression head
    with pytest.raises(ConfigError, match="no module decoder in the model"):
        plan_init(_source(ROW1, seed=1), path, target, ("decoder",))
    assert parse_modules(" vectornet, memory ,vectornet,") == ("vectornet", "memory")


@pytest.fixture(scope="module")
def cache(synth_raw: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("init_cache")
    build_cache(synth_raw, synth_raw / "map_files", root, config=CacheConfig(scenes_per_shard=8))
    return root


@pytest.fixture(scope="module")
def row1(cache: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A trained row 1 (no TG): the first stage."""
    run = tmp_path_factory.mktemp("row1") / "run"
    train(cache_root=cache, split="train", val_split=None, run_dir=run,
          model_config=ModelConfig(**{**ROW1.__dict__, "hidden": H}), train_config=TC)  # fmt: skip
    return run / "last.pt"


def _cli_train(cache: Path, out: Path, *extra: str) -> str:
    result = CliRunner().invoke(app, ["train", "--cache", str(cache), "--out", str(out),
                                      "--val-split", "", "--hidden", str(H), "--workers", "0",
                                      "--batch-size", "4", "--threads", "1", *extra])  # fmt: skip
    assert result.exit_code == 0, result.output
    return result.output


def test_train_init_from_records_and_reports(
    cache: Path, row1: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Row 7 starts from row 1's VectorNet (the weights the model holds when training starts);
    config.json and the checkpoint record it, init_report.json lists it."""
    at_start: dict[str, torch.Tensor] = {}
    apply = InitPlan.apply

    def spy(plan: InitPlan, model: torch.nn.Module) -> None:
        apply(plan, model)
        at_start.update({k: v.clone() for k, v in model.state_dict().items()})

    monkeypatch.setattr(InitPlan, "apply", spy)
    run = tmp_path / "row7"
    shown = _cli_train(cache, run, "--row", "7", "--max-steps", "1", "--init-from", str(row1))
    assert "initialized 24 tensors" in shown and "of vectornet from" in shown
    source = load_checkpoint(row1)["model"]
    vn = [k for k in at_start if k.startswith("vectornet.")]
    assert len(vn) == 24 and all(torch.equal(at_start[k], source[k]) for k in vn)
    ckpt = load_checkpoint(run / "last.pt")
    assert ckpt["step"] == 1 and ckpt["model"].keys() == at_start.keys()
    record = json.loads((run / "config.json").read_text())["init_from"]
    assert record == ckpt["init_from"]
    assert record["sha256"] == file_sha256(row1) and record["modules"] == ["vectornet"]
    assert record["path"] == str(row1) and record["source_step"] == 1
    report = json.loads((run / "init_report.json").read_text())
    assert {t["name"] for t in report["initialized"]} == set(vn)
    assert all(t["shape"] == list(source[t["name"]].shape) for t in report["initialized"])


def test_resume_keeps_the_record_and_never_reapplies(
    cache: Path, row1: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    run = tmp_path / "row7"
    _cli_train(cache, run, "--row", "7", "--max-steps", "1", "--init-from", str(row1))
    first = load_checkpoint(run / "last.pt")["init_from"]
    other = _saved(
        tmp_path, "other.pt", _source(ModelConfig(**{**ROW1.__dict__, "hidden": H}), seed=3)
    )
    target = build_model(ModelConfig(**{**ROW7.__dict__, "hidden": H}))
    plan = plan_init(load_checkpoint(other), other, target, ("vectornet",))

    def reapplied(*_: object) -> None:
        pytest.fail("a resumed run applied an init")

    monkeypatch.setattr(InitPlan, "apply", reapplied)
    train(cache_root=cache, split="train", val_split=None, run_dir=run, model_config=ROW7,
          train_config=TrainConfig(**{**TC.__dict__, "max_steps": 2}),
          resume=run / "last.pt", init=plan)  # fmt: skip
    resumed = load_checkpoint(run / "last.pt")
    assert resumed["step"] == 2 and resumed["init_from"] == first
    assert json.loads((run / "config.json").read_text())["init_from"] == first
    assert first["path"] == str(row1)


@pytest.mark.slow  # trains three tiny rows and scores them
def test_ablate_two_stage(cache: Path, tmp_path: Path) -> None:
    """Row 1 runs first even when listed last; the rows with a temporal graph start from its
    VectorNet and say so; row 1 itself has no init."""
    out = tmp_path / "ablate"
    result = CliRunner().invoke(app, ["ablate", "--cache", str(cache), "--out", str(out),
                                      "--rows", "7,1", "--two-stage", "--max-steps", "1",
                                      "--hidden", str(H), "--batch-size", "4", "--workers", "0",
                                      "--val-max-scenes", "4"])  # fmt: skip
    assert result.exit_code == 0, result.output
    assert result.output.index("Table 1 row 1") < result.output.index("Table 1 row 7")
    assert "two-stage" in result.output
    row1 = out / "row-1" / "last.pt"
    assert "init_from" not in json.loads((out / "row-1" / "config.json").read_text())
    record = json.loads((out / "row-7" / "config.json").read_text())["init_from"]
    assert record["path"] == str(row1) and record["modules"] == ["vectornet"]
    assert record["sha256"] == file_sha256(row1)
    results = json.loads((out / "ablation.json").read_text())
    assert set(results["rows"]) == {"1", "7"} and results["two_stage"] is True
    assert "constant velocity" in results


@pytest.mark.slow  # trains a step
def test_official_weights_start_a_run_but_are_not_resumed(cache: Path, tmp_path: Path) -> None:
    """An import-official checkpoint (weights only) fine-tunes through --init-from with every
    module; --resume refuses it in one line."""
    from ftgn.modeling.official import imported_checkpoint, official_payload

    cfg = ModelConfig(**{**ROW7.__dict__, "hidden": H})
    src = tmp_path / "epoch3.pt"
    torch.save({"epoch": 3, "state_dict": official_payload(build_model(cfg).state_dict(),
                                                           module_prefix=True)}, src)  # fmt: skip
    imported = tmp_path / "imported.pt"
    torch.save(imported_checkpoint(src, cfg), imported)
    every = "vectornet,memory,temporal,context,head"
    _cli_train(cache, tmp_path / "ft", "--max-steps", "1", "--init-from", str(imported),
               "--init-modules", every)  # fmt: skip
    assert load_checkpoint(tmp_path / "ft" / "last.pt")["init_from"]["tensors"] == 164
    result = CliRunner().invoke(app, ["train", "--cache", str(cache), "--out", str(tmp_path / "r"),
                                      "--workers", "0", "--resume", str(imported)])  # fmt: skip
    assert result.exit_code == 1 and "not resumed" in result.output, result.output
    assert "Traceback" not in result.output
