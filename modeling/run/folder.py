"""The run folder: what a run writes into it, and the rule that no run is lost silently."""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING, Any

import torch

import ftgn
from ftgn.errors import ConfigError
from ftgn.modeling.checkpoints import CHECKPOINT_FORMAT, save_checkpoint
from ftgn.modeling.distributed import DistInfo, any_rank
from ftgn.modeling.hashes import ORDER_START, combined_hash, state_digests
from ftgn.modeling.init_from import REPORT_FILE
from ftgn.modeling.run.log import HASHES, METRICS, TB_EVENTS
from ftgn.pipeline.config import to_dict

if TYPE_CHECKING:
    from ftgn.modeling.train import Run

RUN_FILES = (
    "last.pt", "config.json", "history.json", "epoch-*.pt", METRICS, HASHES, TB_EVENTS, REPORT_FILE,
)  # fmt: skip
"""What :func:`~ftgn.modeling.train.train` writes into a run folder (patterns of
:func:`previous_run`)."""


def previous_run(run_dir: Path) -> list[Path]:
    """The files of an earlier run in ``run_dir`` (none when it is new or empty)."""
    if not run_dir.is_dir():
        return []
    return sorted({p for pattern in RUN_FILES for p in run_dir.glob(pattern) if p.is_file()})


def claim_run_dir(run_dir: Path, info: DistInfo, *, resuming: bool, overwrite: bool) -> None:
    """Never lose a run silently: a run folder holding an earlier run is refused unless this
    run resumes (it continues what is there) or ``overwrite`` is set (then the earlier run's
    files go first, so no stale epoch checkpoint or history stays behind). Rank 0 decides, and
    every rank refuses alike (or the others would wait for it forever)."""
    if run_dir.exists() and not run_dir.is_dir():
        raise ConfigError("is a file; expected a folder for the run", path=run_dir)
    found = previous_run(run_dir) if info.is_main else []
    if any_rank(bool(found) and not resuming and not overwrite, info):
        names = ", ".join(p.name for p in found[:6]) or "its files"
        last = run_dir / "last.pt"
        if last.is_file():
            raise ConfigError(f"holds a run already ({names}); continue it with --resume {last}, "
                              "or replace it with --overwrite", path=run_dir)  # fmt: skip
        raise ConfigError(f"holds a run that saved no checkpoint ({names}): nothing to resume; "
                          "replace it with --overwrite", path=run_dir)  # fmt: skip
    if overwrite and not resuming:
        for path in found:
            path.unlink()


def read_run_config(run_dir: Path) -> dict[str, Any]:
    """``RUN/config.json`` (both configs, the dataset version, the cache and the threads)."""
    path = run_dir / "config.json"
    if not path.is_file():
        raise ConfigError("not a run folder: it has no config.json", path=run_dir)
    try:
        config: dict[str, Any] = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise ConfigError(f"config.json is not JSON ({exc.msg})", path=path) from None
    return config


def write_run_config(
    run: Run, *, cache_root: str | Path, split: str, val_split: str | None
) -> None:  # fmt: skip
    """``config.json``: both configs, the dataset version, where the data came from and the
    thread count used (what ``ftgn repro`` re-runs the run from), readable without torch."""
    run.run_dir.mkdir(parents=True, exist_ok=True)
    if run.dist.is_main:
        config = {"model": to_dict(run.model_config), "train": to_dict(run.tc),
                  "dataset_version": run.cache.version_id, "cache": _location(cache_root),
                  "split": split, "val_split": val_split, "world_size": run.dist.world_size,
                  "threads_used": torch.get_num_threads(),
                  "segments": run_segments(run, torch.get_num_threads())}  # fmt: skip
        if run.init_from is not None:
            config["init_from"] = run.init_from
        (run.run_dir / "config.json").write_text(json.dumps(config, indent=1))


def run_segments(run: Run, threads: int) -> list[dict[str, Any]]:
    """Each invocation of the run so far: the step it started from and the threads and loader
    workers it ran with (``ftgn repro`` replays each part as it ran). A resumed run adds one to
    the segments its ``config.json`` lists; a new run starts the list."""
    path = run.run_dir / "config.json"
    earlier: list[dict[str, Any]] = []
    if run.step > 0 and path.is_file():
        try:
            earlier = [g for g in json.loads(path.read_text()).get("segments", [])
                       if int(g["from_step"]) < run.step]  # fmt: skip
        except (json.JSONDecodeError, KeyError, TypeError, ValueError):
            earlier = []
    return [*earlier, {"from_step": run.step, "threads": threads,
                       "num_workers": run.tc.num_workers}]  # fmt: skip


def _location(cache_root: str | Path) -> str:
    """A local cache as an absolute path (so ``ftgn repro`` finds it from anywhere), a URL as is."""
    text = str(cache_root)
    return text if "://" in text else str(Path(text).resolve())


def restore_run(run: Run, ckpt: dict[str, Any], *, same_version: bool) -> None:
    """Weights, optimizer, step, history and the loader's position of ``ckpt``. A position saved
    with another world size or on another dataset version cannot be resumed exactly: the run
    goes on at the next epoch boundary instead."""
    run.core.load_state_dict(ckpt["model"])
    run.optimizer.load_state_dict(ckpt["optimizer"])
    run.step, run.history = int(ckpt["step"]), list(ckpt["history"])
    run.data_order = str(ckpt.get("data_order_hash", ORDER_START))  # older checkpoints: none
    state = dict(ckpt["data_state"])
    if state["world_size"] != run.dist.world_size or not same_version:
        run.stream.resume_at_next_epoch(state)
    else:
        run.stream.load_state_dict({**state, "rank": run.dist.rank})


def save_run(run: Run, name: str) -> None:
    """``run_dir/name``: a checkpoint that describes itself (rank 0 writes it)."""
    if not run.dist.is_main:
        return
    payload = {
        "format": CHECKPOINT_FORMAT, "ftgn_version": ftgn.__version__,
        "model_config": to_dict(run.model_config), "train_config": to_dict(run.tc),
        "epoch": run.stream.epoch, "step": run.step, "data_state": run.stream.state_dict(),
        "dataset_version": run.cache.version_id, "history": run.history,
        "model": run.core.state_dict(), "optimizer": run.optimizer.state_dict(),
        "init_from": run.init_from,
        "params_hash": combined_hash(state_digests(run.core.state_dict())),
        "data_order_hash": run.data_order,
    }  # fmt: skip
    path = run.run_dir / name
    save_checkpoint(path, payload)
    run.reporter.on_checkpoint(path)
