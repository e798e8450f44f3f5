"""``--max-scenes N`` scores exactly the first N scenes, in every row (model and baseline)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
from typer.testing import CliRunner

from ftgn.cli.ftgn import app
from ftgn.errors import ConfigError
from ftgn.modeling.checkpoints import load_checkpoint, model_from_checkpoint
from ftgn.modeling.evaluate import constant_velocity_metrics, evaluate, predict
from ftgn.modeling.model import ModelConfig, build_model
from ftgn.modeling.train import TrainConfig, train
from ftgn.pipeline.cache.builder.driver import build_cache
from ftgn.pipeline.cache.read.split_reader import open_cache
from ftgn.pipeline.config import CacheConfig
from ftgn.pipeline.format_registry import get_format

N = 13
"""Scenes to score: not a multiple of the batch size, more than one batch, fewer than the split."""
BATCH = 8
CFG = CacheConfig(scenes_per_shard=6)
"""Shards that do not line up with the batches either."""


@pytest.fixture(scope="module")
def caches(synth_raw: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """(the train split's cache, a cache built from a raw folder of only its first N files)."""
    full = tmp_path_factory.mktemp("full")
    build_cache(synth_raw, synth_raw / "map_files", full, splits=["train"], config=CFG, workers=1)
    files = get_format("av1").discover(synth_raw, ["train"])["train"]
    assert len(files) > N
    first = files[:N]
    cache = open_cache(full, "train")
    assert [cache.scene(i).scene_id for i in range(N)] == [p.stem for p in first]
    raw = tmp_path_factory.mktemp("first") / "raw"
    (raw / "train" / "data").mkdir(parents=True)
    for p in first:
        shutil.copyfile(p, raw / "train" / "data" / p.name)
    small = tmp_path_factory.mktemp("small")
    build_cache(raw, synth_raw / "map_files", small, splits=["train"], config=CFG, workers=1)
    assert len(open_cache(small, "train")) == N
    return full, small


@pytest.fixture(scope="module")
def checkpoint(caches: tuple[Path, Path], tmp_path_factory: pytest.TempPathFactory) -> Path:
    run = tmp_path_factory.mktemp("run")
    tc = TrainConfig(epochs=1, max_steps=2, batch_size=BATCH, num_workers=0, threads=1)
    train(cache_root=caches[0], split="train", val_split=None, run_dir=run,
          model_config=ModelConfig(hidden=32), train_config=tc)  # fmt: skip
    return run / "last.pt"


def _eval_json(checkpoint: Path, cache: Path, *extra: str) -> dict[str, dict[str, float]]:
    args = ["eval", "--checkpoint", str(checkpoint), "--cache", str(cache), "--split", "train",
            "--batch-size", str(BATCH), "--json", "--allow-other-version", *extra]  # fmt: skip
    res = CliRunner().invoke(app, args)
    assert res.exit_code == 0, res.output
    rows: dict[str, dict[str, float]] = json.loads(res.stdout)
    return rows


def test_eval_max_scenes_equals_eval_of_a_cache_of_those_scenes(
    caches: tuple[Path, Path], checkpoint: Path
) -> None:
    full, small = caches
    limited = _eval_json(checkpoint, full, "--max-scenes", str(N))
    alone = _eval_json(checkpoint, small)
    assert set(limited) == {"FTGN", "constant velocity (K=1)"}
    assert limited == alone
    assert limited != _eval_json(checkpoint, full)  # the limit is not a no-op here


@pytest.mark.parametrize("num_workers", [0, 1])
def test_every_row_scores_exactly_the_first_n_scenes(
    caches: tuple[Path, Path], checkpoint: Path, num_workers: int
) -> None:
    full, small = caches
    model = model_from_checkpoint(load_checkpoint(checkpoint))
    cache, alone = open_cache(full, "train"), open_cache(small, "train")
    ids = [sid for p in predict(model, cache, batch_size=BATCH, max_scenes=N,
                                num_workers=num_workers) for sid in p.scene_ids]  # fmt: skip
    assert ids == [s.scene_id for s in alone]
    assert evaluate(model, cache, batch_size=BATCH, max_scenes=N, num_workers=num_workers) == (
        evaluate(model, alone, batch_size=BATCH)
    )
    assert constant_velocity_metrics(cache, max_scenes=N) == constant_velocity_metrics(alone)
    # The limit past the split's end is the whole split; zero scenes is no batch at all.
    assert len([p for p in predict(model, alone, batch_size=BATCH, max_scenes=10 * N)]) == 2
    assert list(predict(model, cache, batch_size=BATCH, max_scenes=0)) == []


def test_a_negative_limit_is_refused(caches: tuple[Path, Path]) -> None:
    model = build_model(ModelConfig(hidden=32))
    with pytest.raises(ConfigError, match="max_scenes"):
        evaluate(model, open_cache(caches[0], "train"), max_scenes=-1)
