"""Training: stream the cache, optimize FTGN, validate, checkpoint, resume (FTGN_SPEC §3).

:func:`train` reads top to bottom like nanoGPT's loop: the ranks (DDP when launched by torchrun),
the cache and, when resuming, the checkpoint's configs; :func:`setup` of the model, optimizer and
loader; :func:`restore` of the checkpoint's state; then per epoch :func:`train_step` after
:func:`train_step` (a :func:`log` line every ``log_every`` steps, :func:`should_stop` after each),
then :func:`validate` when due and :func:`save` of ``last.pt``.

A checkpoint records both configs, the epoch, the step, the loader's position, the dataset
version and the parameter and data-order hashes (:mod:`.checkpoints`, whose helpers this module
re-exports); resuming from it continues the same run, bit for bit. Each step and validation is
logged as it happens (:mod:`.runlog`: ``metrics.jsonl``, ``hashes.jsonl``, TensorBoard).
A cache of another version is refused unless ``allow_other_version`` is set; then the
run goes on at the next epoch boundary, since the saved position is one of the other version.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import Any

import torch
from torch import Tensor, nn

from ftgn.errors import CheckpointError, ConfigError, FtgnError
from ftgn.modeling.batch import Batch
from ftgn.modeling.checkpoints import (
    check_dataset_version,
    load_checkpoint,
    model_from_checkpoint,
    save_checkpoint,
)
from ftgn.modeling.collate import collate
from ftgn.modeling.data import ShardStream, StreamLoader, make_loader
from ftgn.modeling.distributed import (
    DistInfo,
    any_rank,
    barrier,
    device_for,
    setup_distributed,
    wrap_model,
)
from ftgn.modeling.evaluate import evaluate
from ftgn.modeling.hashes import ORDER_START, combined_hash, next_order_hash, state_digests
from ftgn.modeling.init_from import InitPlan
from ftgn.modeling.model import FTGN, ModelConfig, build_model
from ftgn.modeling.model.bf16 import precision_forward
from ftgn.modeling.progress import LossWindow, Reporter, StepInfo
from ftgn.modeling.run.folder import claim_run_dir, restore_run, save_run, write_run_config
from ftgn.modeling.run.log import RunLog
from ftgn.modeling.run.stop_request import StopRequest
from ftgn.modeling.train_config import TrainConfig, resumed_config
from ftgn.pipeline.cache.read.split_reader import CacheSplit, open_cache
from ftgn.pipeline.config import from_dict


class Interrupted(FtgnError):
    """Ctrl-C (SIGINT) stopped training after a step, and ``last.pt`` holds that step: the
    message says where and how to go on (exit 130, as a shell reports a program stopped by
    Ctrl-C). Defined here, not in ``ftgn.errors``: that module is code the shard writer imports,
    hashed into every dataset version id."""

    exit_code = 130


@dataclass(frozen=True, kw_only=True)
class TrainResult:
    run_dir: Path
    epoch: int
    step: int
    finished: bool
    history: list[dict[str, Any]] = field(default_factory=list)


@dataclass(eq=False, kw_only=True)
class Run:
    """What one invocation trains with; ``step`` and ``history`` advance as it goes."""

    tc: TrainConfig
    model_config: ModelConfig
    dist: DistInfo
    device: torch.device
    core: FTGN
    """The model itself (checkpoints, validation, the loss)."""
    model: nn.Module
    """``core``, under DDP when distributed (the forward pass)."""
    optimizer: torch.optim.Optimizer
    stream: ShardStream
    loader: StreamLoader
    cache: CacheSplit
    val_cache: CacheSplit | None
    run_dir: Path
    reporter: Reporter
    log: RunLog
    step: int = 0
    history: list[dict[str, Any]] = field(default_factory=list)
    init_from: dict[str, Any] | None = None
    """Where some modules' initial weights came from (:mod:`.init_from`), or None."""
    data_order: str = ORDER_START
    """Running hash of the scene ids of every batch so far (:mod:`.hashes`)."""


def train(
    *, cache_root: str | Path, split: str, val_split: str | None, run_dir: Path,
    model_config: ModelConfig, train_config: TrainConfig, resume: Path | None = None,
    allow_other_version: bool = False, overwrite: bool = False, reporter: Reporter | None = None,
    on_step_hook: Callable[[FTGN, int], None] | None = None, init: InitPlan | None = None,
) -> TrainResult:  # fmt: skip
    """Train into ``run_dir``. A run folder that holds a run already is refused unless the run
    is resumed (``resume``) or ``overwrite`` replaces it (:func:`claim_run_dir`). ``init`` sets
    some modules' initial weights of a new run (a resumed run keeps its checkpoint's)."""
    info = setup_distributed()
    claim_run_dir(run_dir, info, resuming=resume is not None, overwrite=overwrite)
    cache = open_cache(cache_root, split)
    ckpt = load_checkpoint(resume) if resume is not None else None
    if ckpt is not None and "optimizer" not in ckpt:
        raise CheckpointError("holds weights only (ftgn import-official): it starts a new run "
                              "with --init-from, and is not resumed", path=resume)  # fmt: skip
    same_version = ckpt is None or check_dataset_version(
        ckpt, cache, allow_other_version=allow_other_version
    )
    if ckpt is not None:  # the checkpoint's model and recipe; only the stopping rules may change
        model_config = from_dict(ModelConfig, ckpt["model_config"])
        train_config = resumed_config(ckpt["train_config"], train_config)
    run = setup(info, cache, model_config, train_config, run_dir=run_dir,
                val_cache=open_cache(cache_root, val_split) if val_split else None,
                reporter=(reporter or Reporter()) if info.is_main else Reporter())  # fmt: skip
    if ckpt is not None:
        restore_run(run, ckpt, same_version=same_version)
        run.init_from = ckpt.get("init_from")  # recorded, never applied again
    elif init is not None:
        init.apply(run.core)
        run.init_from = init.record
        if info.is_main:
            init.write_report(run_dir)
    run.model = wrap_model(run.core, info, run.device)  # after restore: DDP broadcasts rank 0's
    write_run_config(run, cache_root=cache_root, split=split, val_split=val_split)
    run.log = RunLog(run_dir, resume_step=None if ckpt is None else run.step, enabled=info.is_main)
    try:
        with StopRequest() as stop:
            _loop(run, on_step_hook, stop)
    finally:
        run.log.close()
    if info.is_main:
        (run_dir / "history.json").write_text(json.dumps(run.history, indent=1))
    barrier(info)
    return TrainResult(run_dir=run_dir, epoch=run.stream.epoch, step=run.step,
                       finished=run.stream.epoch >= run.tc.epochs, history=run.history)  # fmt: skip


def _loop(run: Run, on_step_hook: Callable[[FTGN, int], None] | None,
          stop: StopRequest | None = None) -> None:  # fmt: skip
    """The epochs: steps, log lines, stops, validations and checkpoints."""
    tc = run.tc
    total = planned_steps(run)
    run.reporter.on_start(total, run.step)
    deadline = None if tc.max_minutes is None else time.perf_counter() + tc.max_minutes * 60
    window, stopped = LossWindow(), False
    run.core.train()
    while run.stream.epoch < tc.epochs and not stopped:
        epoch = run.stream.epoch
        for group in run.optimizer.param_groups:
            group["lr"] = tc.lr_at(epoch)
        window.restart_clock()
        t0 = time.perf_counter()
        for batch in run.loader:
            losses = train_step(run, batch)
            window.add(losses, batch.batch_size)
            now = time.perf_counter()
            record_step(run, batch, losses, epoch, now - t0)  # loading included
            t0 = now
            if on_step_hook:
                on_step_hook(run.core, run.step)
            if run.step % tc.log_every == 0 or run.step == total:
                log(run, window, epoch, total)
            stopped = should_stop(run, deadline)
            if stopped:  # a Ctrl-C on the last step: the run is done, not interrupted
                break
            if stop is not None and any_rank(stop.requested, run.dist):
                save_run(run, "last.pt")
                raise Interrupted(
                    f"interrupted at step {run.step}; saved {run.run_dir / 'last.pt'} (step "
                    f"{run.step}); continue with --resume {run.run_dir / 'last.pt'}"
                )
            if tc.checkpoint_every is not None and run.step % tc.checkpoint_every == 0:
                save_run(run, "last.pt")
        epoch_done = run.stream.epoch > epoch
        if stopped or (epoch_done and ((epoch + 1) % tc.val_every == 0 or epoch + 1 == tc.epochs)):
            validate(run, epoch)
        save_run(run, "last.pt")
        if epoch_done and epoch + 1 == tc.epochs:
            save_run(run, f"epoch-{epoch:03d}.pt")
        finished = stopped or run.stream.epoch >= tc.epochs
        if not finished and stop is not None and any_rank(stop.requested, run.dist):
            raise Interrupted(f"interrupted at step {run.step}; saved {run.run_dir / 'last.pt'} "
                              f"(step {run.step}); continue with --resume "
                              f"{run.run_dir / 'last.pt'}")  # fmt: skip


def setup(
    info: DistInfo, cache: CacheSplit, model_config: ModelConfig, tc: TrainConfig, *,
    run_dir: Path, val_cache: CacheSplit | None, reporter: Reporter,
) -> Run:  # fmt: skip
    """Threads and seed, then the model, its optimizer and this rank's stream and loader."""
    if tc.threads:
        torch.set_num_threads(tc.threads)
    torch.manual_seed(tc.seed)
    if tc.batch_size % info.world_size:
        raise ConfigError(
            f"batch size {tc.batch_size} does not split over {info.world_size} ranks",
            field="batch_size",
        )
    device = device_for(info)
    core = build_model(model_config, dtype=tc.dtype).recompute_memory(tc.recompute_memory)
    core = core.to(device=device)
    stream = ShardStream(
        cache, seed=tc.seed, rank=info.rank, world_size=info.world_size, shuffle=True,
        buffer_size=tc.shuffle_buffer, augment=tc.augment and cache.num_variants > 0,
    )  # fmt: skip
    loader = make_loader(stream, tc.batch_size // info.world_size, tc.num_workers,
                         collate_fn=partial(collate, config=model_config))  # fmt: skip
    return Run(
        tc=tc, model_config=model_config, dist=info, device=device, core=core, model=core,
        optimizer=torch.optim.Adam(core.parameters(), lr=tc.lr_at(0)), stream=stream,
        loader=loader, cache=cache, val_cache=val_cache, run_dir=run_dir, reporter=reporter,
        log=RunLog(run_dir, resume_step=None, enabled=False),
    )  # fmt: skip


def planned_steps(run: Run) -> int:
    """Optimizer steps of the whole run (all epochs, or ``max_steps``), for progress and ETA."""
    total = run.tc.epochs * math.ceil(len(run.stream) / run.loader.chunk)
    return total if run.tc.max_steps is None else min(total, run.tc.max_steps)


def train_step(run: Run, batch: Batch) -> dict[str, Tensor]:
    """One optimizer step on this rank's part of the global batch; the loss terms (bf16: the
    model on bf16 copies of the fp32 weights, :mod:`.model.bf16`; loss and optimizer fp32)."""
    batch = batch.to(run.device, dtype=run.tc.dtype)
    losses = run.core.loss(batch, precision_forward(run.model, batch, run.tc.precision))
    run.optimizer.zero_grad(set_to_none=True)
    losses["total"].backward()  # type: ignore[no-untyped-call]  # untyped in torch's stubs
    run.optimizer.step()
    run.step += 1
    return losses


def record_step(
    run: Run, batch: Batch, losses: dict[str, Tensor], epoch: int, seconds: float
) -> None:  # fmt: skip
    """Advance the data-order hash; rank 0 logs the step's losses and parameter digests."""
    run.data_order = next_order_hash(run.data_order, batch.scene_ids)
    if not run.dist.is_main:
        return
    digests = state_digests(run.core.state_dict())
    run.log.step(
        step=run.step, epoch=epoch, lr=float(run.optimizer.param_groups[0]["lr"]),
        losses={k: float(v.detach()) for k, v in losses.items()},
        scenes_per_s=batch.batch_size * run.dist.world_size / max(seconds, 1e-9),
        params=combined_hash(digests), data_order=run.data_order, tensors=list(digests.values()),
    )  # fmt: skip


def log(run: Run, window: LossWindow, epoch: int, total: int) -> None:
    """One log line of the window's losses, all-reduced: every rank calls it at the same step."""
    losses, rate = window.flush(run.dist, run.device)
    run.reporter.on_step(StepInfo(epoch=epoch, step=run.step, losses=losses, scenes_per_s=rate,
                                  progress=run.step / max(total, 1)))  # fmt: skip


def should_stop(run: Run, deadline: float | None) -> bool:
    """``max_steps`` reached or the time budget spent, decided alike on every rank (or the others
    would wait in an all-reduce forever)."""
    out_of_time = deadline is not None and any_rank(time.perf_counter() > deadline, run.dist)
    return out_of_time or (run.tc.max_steps is not None and run.step >= run.tc.max_steps)


def validate(run: Run, epoch: int) -> None:
    """Metrics of the validation split after ``epoch`` (rank 0), added to the history once per
    step."""
    if run.val_cache is None or not run.dist.is_main:
        return
    if run.history and run.history[-1]["step"] == run.step:
        return
    metrics = evaluate(run.core, run.val_cache, batch_size=run.tc.batch_size,
                       device=str(run.device), max_scenes=run.tc.val_max_scenes)  # fmt: skip
    run.history.append({"epoch": epoch, "step": run.step, **metrics})
    run.log.validation(step=run.step, epoch=epoch, metrics=metrics)
    run.reporter.on_eval(epoch, metrics)


__all__ = [
    "Reporter", "Run", "StepInfo", "TrainConfig", "TrainResult", "load_checkpoint",
    "model_from_checkpoint", "save_checkpoint", "train",
]  # fmt: skip
