"""Argoverse 2 through the pipeline on the real sample (``av2_sample.py``): format detection,
config, ``build-cache --format av2``, verify, render, and a model with AV2 horizons."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from av2_sample import SCENARIO_ID, copy_scenario, sample_dir
from typer.testing import CliRunner

from ftgn.cli.prep import app as prep_app
from ftgn.cli.prep.build_cache import load_config
from ftgn.errors import ConfigError
from ftgn.modeling.evaluate import evaluate, predict
from ftgn.modeling.metrics import batch_metrics
from ftgn.modeling.model import ModelConfig
from ftgn.modeling.train import TrainConfig, load_checkpoint, model_from_checkpoint, train
from ftgn.pipeline.cache.read.split_reader import open_cache
from ftgn.pipeline.cache.store import manifest as mf
from ftgn.pipeline.cache.store import version_id as fingerprint
from ftgn.pipeline.cache.verify.check import verify_cache
from ftgn.pipeline.config import AV2_CITIES, CacheConfig, SceneConfig, av2_scene_config
from ftgn.pipeline.format_registry import detect_format, get_format
from ftgn.pipeline.records import SceneRecord
from ftgn.pipeline.render import render_scene

CFG = av2_scene_config()
MIN_PNG_BYTES = 20_000


@pytest.fixture(scope="session")
def av2_dir(shared_data: Path) -> Path:
    return sample_dir(shared_data)


@pytest.fixture(scope="module")
def scene(av2_dir: Path) -> SceneRecord:
    fmt = get_format("av2")
    return fmt.read_scene(
        av2_dir / f"scenario_{SCENARIO_ID}.parquet", "val", CFG, fmt.open_maps({})
    )


# ----------------------------------------------------------------------------- formats, config


def test_detect_format(av2_dir: Path, tiny_root: Path, tmp_path: Path) -> None:
    copy_scenario(av2_dir, tmp_path / "raw" / "val")
    assert detect_format(tmp_path / "raw") == "av2"
    assert detect_format(tiny_root) == "av1"
    with pytest.raises(ConfigError, match="cannot detect"):
        detect_format(tmp_path / "raw" / "val")


def test_format_is_config_and_enters_the_version_id() -> None:
    hashes = {"train/x": "0" * 64}
    code = fingerprint.code_version()
    a = fingerprint.version_id(hashes, CacheConfig(), 1, code)
    b = fingerprint.version_id(hashes, CacheConfig(format="av2", scene=CFG), 1, code)
    c = fingerprint.version_id(hashes, CacheConfig(format="av2", scene=SceneConfig()), 1, code)
    assert len({a, b, c}) == 3
    # CacheConfig(format="av2") has AV2's scene defaults: the same version as b.
    assert fingerprint.version_id(hashes, CacheConfig(format="av2"), 1, code) == b
    with pytest.raises(ConfigError, match="format 'av3'"):
        CacheConfig(format="av3")


def test_cli_config_defaults_to_av2_horizons_unless_the_file_says(tmp_path: Path) -> None:
    cfg = load_config(None, None, None, "av2")
    assert cfg.format == "av2" and cfg.scene == CFG
    path = tmp_path / "c.json"
    path.write_text(json.dumps({"scene": {"future_steps": 30}}))
    cfg = load_config(path, None, None, "av2")
    assert (cfg.scene.obs_steps, cfg.scene.future_steps, cfg.scene.cities) == (50, 30, AV2_CITIES)
    assert load_config(None, None, None, "av1") == CacheConfig()
    path.write_text(json.dumps({"format": "av2"}))
    assert load_config(path, None, None, "auto").scene == CFG


def test_cli_av1_needs_maps(tiny_root: Path, tmp_path: Path) -> None:
    r = CliRunner().invoke(
        prep_app, ["build-cache", str(tiny_root), "--cache", str(tmp_path / "c"), "--format", "av1"]
    )
    assert r.exit_code == 2 and "--maps" in r.output, r.output


# ----------------------------------------------------------------------------- cache, model


@pytest.fixture(scope="module")
def av2_cache(av2_dir: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The sample as a train and a val scene, built with `ftgn-prep build-cache --format av2`."""
    base = tmp_path_factory.mktemp("av2")
    for split in ("train", "val"):
        copy_scenario(av2_dir, base / "raw" / split)
    out = base / "cache"
    args = ["build-cache", str(base / "raw"), "--cache", str(out), "--format", "av2"]
    r = CliRunner().invoke(prep_app, [*args, "--workers", "0"])
    assert r.exit_code == 0, r.output
    return out


def test_cache_builds_verifies_and_round_trips(av2_cache: Path, scene: SceneRecord) -> None:
    assert verify_cache(av2_cache) == []
    r = CliRunner().invoke(prep_app, ["verify", "--cache", str(av2_cache)])
    assert r.exit_code == 0 and "2 scenes" in r.output, r.output
    manifest = mf.read_manifest(mf.resolve_version(av2_cache))
    assert manifest["format"] == "av2" and manifest["inputs"]["maps"] == {}
    assert manifest["config"]["scene"]["obs_steps"] == 50
    assert manifest["splits"]["val"]["cities"] == {"austin": 1}
    cached = open_cache(av2_cache, "val").scene(0)
    assert cached.equals(scene)
    assert cached.agent_object_type.dtype == np.int8


def test_render(av2_cache: Path, tmp_path: Path) -> None:
    s = open_cache(av2_cache, "val").scene(0)
    out = render_scene(s, tmp_path / "av2.png", title="AV2 sample")
    assert out.stat().st_size > MIN_PNG_BYTES
    r = CliRunner().invoke(
        prep_app,
        [
            "render",
            "--cache",
            str(av2_cache),
            "--scene",
            SCENARIO_ID,
            "--out",
            str(tmp_path / "b.png"),
        ],
    )
    assert r.exit_code == 0 and (tmp_path / "b.png").stat().st_size > MIN_PNG_BYTES, r.output


@pytest.mark.slow  # trains, then predicts and evaluates
def test_model_with_av2_horizons_trains_and_predicts(av2_cache: Path, tmp_path: Path) -> None:
    torch.manual_seed(0)
    mc = ModelConfig(obs_steps=50, future_steps=60, hidden=32)
    assert mc.max_vectors == 49 and mc.num_time_steps == 25
    tc = TrainConfig(epochs=3, batch_size=1, max_steps=3, num_workers=0, log_every=1, val_every=1,
                     threads=1, augment=False)  # fmt: skip
    result = train(cache_root=av2_cache, split="train", val_split="val", run_dir=tmp_path / "run",
                   model_config=mc, train_config=tc)  # fmt: skip
    assert result.step == 3 and result.history
    model = model_from_checkpoint(load_checkpoint(tmp_path / "run" / "last.pt"))
    val = open_cache(av2_cache, "val")
    (p,) = list(predict(model, val, batch_size=1))
    assert p.trajectories.shape == (1, 6, 60, 2) and p.ground_truth is not None
    assert np.isclose(p.probabilities.sum(), 1.0)
    per_scene = batch_metrics(p.trajectories, p.ground_truth, p.probabilities, max_guesses=6,
                              horizon=60, miss_threshold_m=2.0)  # fmt: skip
    metrics = evaluate(model, val, batch_size=1)
    assert metrics["minFDE"] == pytest.approx(float(per_scene["minFDE"][0]))
    assert all(np.isfinite(v) for v in metrics.values())
    # FDE is taken at the 60th step: the city-frame ground truth ends at the focal track's end.
    s = val.scene(0)
    assert np.allclose(p.ground_truth[0, -1], s.to_city(s.future_xy[-1]))
