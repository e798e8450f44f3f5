"""``ftgn repro``: re-run the first K steps of a run and compare them with what it recorded.

The run's ``config.json`` holds both configs, the cache, the split and the thread count it used;
its ``hashes.jsonl`` holds per step the digest of every tensor and the data-order hash
(:mod:`.runlog`). The replay trains the same configs into a scratch folder, without validation
(which never changes the weights), and the two records are compared step by step: the first
step whose data order or parameters differ is the divergence, named by its first tensor.
"""

from __future__ import annotations

import dataclasses
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ftgn.errors import ConfigError, DataError
from ftgn.modeling.model import ModelConfig, build_model
from ftgn.modeling.run.folder import read_run_config
from ftgn.modeling.run.log import HASHES, read_jsonl
from ftgn.modeling.train import train
from ftgn.modeling.train_config import TrainConfig
from ftgn.pipeline.config import from_dict


@dataclass(frozen=True, kw_only=True)
class Divergence:
    step: int
    what: str
    """``"data order"`` (another batch was drawn) or the first tensor that differs."""


@dataclass(frozen=True, kw_only=True)
class ReproResult:
    steps: int
    threads: int
    divergence: Divergence | None


def recorded_steps(run_dir: Path) -> list[dict[str, Any]]:
    """The run's per-step hashes, one record per step from step 1 on."""
    records = read_jsonl(run_dir / HASHES)
    if not records:
        raise DataError(
            f"has no {HASHES} (trained before ftgn recorded per-step hashes?)", path=run_dir
        )
    if [int(r["step"]) for r in records] != list(range(1, len(records) + 1)):
        raise DataError(f"{HASHES} does not hold each step once from step 1", path=run_dir)
    return records


def first_divergence(
    recorded: list[dict[str, Any]], replayed: list[dict[str, Any]], names: list[str]
) -> Divergence | None:
    """The first step where the replay's data order or parameters differ from the record's."""
    for a, b in zip(recorded, replayed, strict=False):
        if a["data_order"] != b["data_order"]:
            return Divergence(step=int(a["step"]), what="data order")
        if a["params"] != b["params"]:
            pairs = zip(a["tensors"], b["tensors"], strict=False)
            i = next((i for i, (x, y) in enumerate(pairs) if x != y), 0)
            return Divergence(step=int(a["step"]), what=names[i] if i < len(names) else f"#{i}")
    if len(replayed) < len(recorded):
        return Divergence(step=len(replayed) + 1, what="the replay stopped early")
    return None


def replay_plan(config: dict[str, Any], steps: int, *, threads: int | None,
                num_workers: int | None,
                default: tuple[int | None, int]) -> list[tuple[int, int | None, int]]:  # fmt: skip
    """(stop at step, threads, loader workers) of each part of the replay: the run's recorded
    segments (each invocation of it, resumes included) up to ``steps``, each with the threads
    and workers it ran with, unless ``threads`` / ``num_workers`` are given for all. A run of
    before segments were recorded is one part."""
    segments = sorted(config.get("segments") or [], key=lambda g: int(g["from_step"]))
    whole = (threads or default[0], default[1] if num_workers is None else num_workers)
    if not segments:
        return [(steps, *whole)]
    if int(segments[0]["from_step"]) > 0:  # begun before segments were recorded: one part
        first = {"from_step": 0, "threads": whole[0] or 0, "num_workers": whole[1]}
        segments = [first, *segments]
    parts = []
    for i, seg in enumerate(segments):
        start = int(seg["from_step"])
        if start >= steps:
            break
        stop = int(segments[i + 1]["from_step"]) if i + 1 < len(segments) else steps
        parts.append((min(stop, steps), threads or int(seg["threads"]) or default[0],
                      int(seg["num_workers"]) if num_workers is None else num_workers))  # fmt: skip
    return parts


def recorded_version(config: dict[str, Any]) -> str:
    """The cache version the run trained on: its recorded cache when that is the version folder,
    else the version's folder under that root (not the root's LATEST, which a later build may
    have moved on); an error naming both when that folder is not there."""
    where, version = str(config["cache"]), str(config.get("dataset_version", ""))
    if "://" in where or not version:
        return where
    root = Path(where)
    folder = root / f"v-{version[:16]}"
    if root.name == folder.name or not (root / "LATEST").is_file():
        return where
    if not (folder / "manifest.json").is_file():
        raise ConfigError(f"the run trained on dataset version v-{version[:16]}, which this "
                          "cache root no longer holds; pass --cache with that version",
                          path=root)  # fmt: skip
    return str(folder)


def repro(
    run_dir: Path, *, steps: int | None = None, cache: str | None = None,
    threads: int | None = None, num_workers: int | None = None,
) -> ReproResult:  # fmt: skip
    """Re-run the first ``steps`` steps (default: all recorded) of ``run_dir`` from its own config
    and cache (or ``cache``), with its thread count (or ``threads``), and compare."""
    config = read_run_config(run_dir)
    if int(config.get("world_size", 1)) != 1:
        raise ConfigError("repro replays single-process runs; this one ran on several ranks")
    recorded = recorded_steps(run_dir)
    k = len(recorded) if steps is None else steps
    if k > len(recorded):
        raise ConfigError(f"--steps {k}: the run recorded {len(recorded)} steps", field="steps")
    model_config = from_dict(ModelConfig, config["model"])
    saved = from_dict(TrainConfig, config["train"])
    used = threads or saved.threads or int(config.get("threads_used", 0)) or None
    parts = replay_plan(config, k, threads=threads, num_workers=num_workers,
                        default=(used, saved.num_workers))  # fmt: skip
    with tempfile.TemporaryDirectory(prefix="ftgn-repro-") as scratch:
        out = Path(scratch) / "run"
        root = cache or recorded_version(config)
        for i, (stop, part_threads, workers) in enumerate(parts):
            tc = dataclasses.replace(saved, max_steps=stop, max_minutes=None,
                                     checkpoint_every=None, threads=part_threads,
                                     num_workers=workers)  # fmt: skip
            train(cache_root=root, split=config["split"], val_split=None, run_dir=out,
                  model_config=model_config, train_config=tc,
                  resume=out / "last.pt" if i else None)  # fmt: skip
        replayed = read_jsonl(out / HASHES)
    names = list(build_model(model_config).state_dict())
    return ReproResult(
        steps=k, threads=used or 0, divergence=first_divergence(recorded[:k], replayed, names)
    )
