"""Training: stream the cache, optimize FTGN, evaluate, checkpoint, resume (FTGN_SPEC §3).

Read top to bottom: config → setup (DDP when launched by torchrun) → resume → the epoch loop →
evaluation and checkpoints. A checkpoint records both configs, the epoch, the step, the loader's
position and the dataset version; resuming from it continues the same run, and a cache of another
version is refused unless ``allow_other_version`` is set.
"""

from __future__ import annotations

import json
import math
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import Any, Literal

import torch
import torch.distributed as dist

import ftgn
from ftgn.errors import CheckpointError, ConfigError, VersionMismatchError
from ftgn.modeling.collate import collate
from ftgn.modeling.data import ShardStream, make_loader
from ftgn.modeling.evaluate import evaluate
from ftgn.modeling.model import FTGN, ModelConfig, build_model
from ftgn.pipeline.cache.reader import open_cache
from ftgn.pipeline.config import from_dict, to_dict


@dataclass(frozen=True, kw_only=True)
class TrainConfig:
    """Optimization and loop settings (defaults: the paper's recipe)."""

    epochs: int = 36
    batch_size: int = 64
    """Global batch (split evenly over DDP ranks)."""
    lr: float = 1e-4
    lr_milestones: tuple[int, ...] = (24, 30)
    """Epochs at which the learning rate is multiplied by ``lr_gamma``."""
    lr_gamma: float = 0.2
    """The paper's "divide by 5"; the official code uses 0.15."""
    seed: int = 0
    augment: bool = True
    """Use the cache's augmentation variants (one per epoch, cycling)."""
    shuffle_buffer: int = 256
    num_workers: int = 2
    val_every: int = 2
    """Evaluate every N epochs (and after the last)."""
    val_max_scenes: int | None = None
    log_every: int = 10
    max_steps: int | None = None
    """Stop (with a resumable checkpoint) after this many optimizer steps in total."""
    max_minutes: float | None = None
    """Stop (with a resumable checkpoint) after this much wall time in this invocation."""
    threads: int | None = None
    """torch intra-op threads (default: torch's choice)."""
    precision: Literal["fp32", "bf16"] = "fp32"
    """bf16: forward and loss under bf16 autocast (weights and optimizer stay fp32). Meant for
    GPUs; on CPUs without fast bf16 kernels it can be slower than fp32."""

    def __post_init__(self) -> None:
        for name in ("epochs", "batch_size", "val_every", "log_every"):
            if getattr(self, name) < 1:
                raise ConfigError(f"{name} must be >= 1", field=name)
        if self.lr <= 0:
            raise ConfigError("lr must be > 0", field="lr")
        if self.precision not in ("fp32", "bf16"):
            raise ConfigError(
                f"precision must be fp32 or bf16, got {self.precision!r}", field="precision"
            )

    def lr_at(self, epoch: int) -> float:
        return self.lr * self.lr_gamma ** sum(epoch >= m for m in self.lr_milestones)


@dataclass
class StepInfo:
    epoch: int
    step: int
    losses: dict[str, float]
    scenes_per_s: float
    progress: float
    """Fraction of this invocation's planned work that is done (for an ETA)."""


@dataclass
class TrainResult:
    run_dir: Path
    epoch: int
    step: int
    finished: bool
    history: list[dict[str, Any]] = field(default_factory=list)


class Reporter:
    """Hooks for progress output (the CLI draws rich bars); the defaults print nothing."""

    def on_start(self, total_steps: int, done_steps: int) -> None: ...
    def on_step(self, info: StepInfo) -> None: ...
    def on_eval(self, epoch: int, metrics: dict[str, float]) -> None: ...
    def on_checkpoint(self, path: Path) -> None: ...


# ----------------------------------------------------------------------------- distributed


@dataclass(frozen=True)
class DistInfo:
    rank: int = 0
    world_size: int = 1
    local_rank: int = 0

    @property
    def is_main(self) -> bool:
        return self.rank == 0


def setup_distributed() -> DistInfo:
    """DDP from torchrun's environment (gloo on CPU, nccl on GPU); single process otherwise."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world <= 1:
        return DistInfo()
    if not dist.is_initialized():
        dist.init_process_group("nccl" if torch.cuda.is_available() else "gloo")
    info = DistInfo(dist.get_rank(), dist.get_world_size(), int(os.environ.get("LOCAL_RANK", 0)))
    if torch.cuda.is_available():
        torch.cuda.set_device(info.local_rank)
    return info


def any_rank(flag: bool, info: DistInfo) -> bool:
    """True on every rank when ``flag`` is true on any (one small all-reduce when distributed)."""
    if info.world_size <= 1:
        return flag
    t = torch.tensor([int(flag)], device=device_for(info))
    dist.all_reduce(t, op=dist.ReduceOp.MAX)
    return bool(t.item())


def mean_over_ranks(
    sums: dict[str, float], steps: int, info: DistInfo, device: torch.device
) -> dict[str, float]:
    """Per-step loss means over the last ``steps`` steps and every rank (the global batch), so
    rank 0 logs what the whole job optimizes, not its own shard. Every rank must call it."""
    names = list(sums)  # the same order on every rank: the loss dict's
    t = torch.tensor([sums[k] for k in names], dtype=torch.float64, device=device)
    if info.world_size > 1:
        dist.all_reduce(t)
    return {k: float(v) for k, v in zip(names, t / (steps * info.world_size), strict=True)}


def device_for(info: DistInfo) -> torch.device:
    return (
        torch.device(f"cuda:{info.local_rank}")
        if torch.cuda.is_available()
        else torch.device("cpu")
    )


# ----------------------------------------------------------------------------- checkpoints


def save_checkpoint(path: Path, payload: dict[str, Any]) -> None:
    """Write atomically: a crash never leaves a half checkpoint under the final name."""
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    torch.save(payload, tmp)
    os.replace(tmp, path)


def load_checkpoint(path: Path) -> dict[str, Any]:
    """Tensors and plain data only (``weights_only``): loading never executes code."""
    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except FileNotFoundError:
        raise ConfigError("checkpoint not found", path=path) from None
    except Exception as exc:
        raise CheckpointError(
            f"not an ftgn checkpoint ({type(exc).__name__}: {exc})", path=path
        ) from None


def model_from_checkpoint(ckpt: dict[str, Any]) -> FTGN:
    model = build_model(from_dict(ModelConfig, ckpt["model_config"]))
    model.load_state_dict(ckpt["model"])
    return model


# ----------------------------------------------------------------------------- the loop


def train(
    *,
    cache_root: str | Path,
    split: str,
    val_split: str | None,
    run_dir: Path,
    model_config: ModelConfig,
    train_config: TrainConfig,
    resume: Path | None = None,
    allow_other_version: bool = False,
    reporter: Reporter | None = None,
    on_step_hook: Callable[[FTGN, int], None] | None = None,
) -> TrainResult:
    tc = train_config
    info = setup_distributed()
    rep = (reporter or Reporter()) if info.is_main else Reporter()  # rank 0 alone reports
    device = device_for(info)
    if tc.threads:
        torch.set_num_threads(tc.threads)
    torch.manual_seed(tc.seed)
    if tc.batch_size % info.world_size:
        raise ConfigError(
            f"batch size {tc.batch_size} does not split over {info.world_size} ranks",
            field="batch_size",
        )
    cache = open_cache(cache_root, split)
    val_cache = open_cache(cache_root, val_split) if val_split else None

    ckpt: dict[str, Any] | None = load_checkpoint(resume) if resume else None
    if ckpt is not None:
        model_config = from_dict(ModelConfig, ckpt["model_config"])
        tc = from_dict(TrainConfig, {**ckpt["train_config"], **_overrides(tc, ckpt)})
        if ckpt["dataset_version"] != cache.version_id and not allow_other_version:
            raise VersionMismatchError(
                f"checkpoint was trained on dataset version {ckpt['dataset_version'][:16]}, "
                f"the cache is {cache.version_id[:16]}; pass --allow-other-version to continue",
                path=cache.root,
            )
    model = build_model(model_config).to(device)
    optimizer = torch.optim.Adam(model.parameters(), lr=tc.lr_at(0))
    stream = ShardStream(
        cache, seed=tc.seed, rank=info.rank, world_size=info.world_size, shuffle=True,
        buffer_size=tc.shuffle_buffer, augment=tc.augment and cache.num_variants > 0,
    )  # fmt: skip
    step, history = 0, []
    if ckpt is not None:
        model.load_state_dict(ckpt["model"])
        optimizer.load_state_dict(ckpt["optimizer"])
        step, history = int(ckpt["step"]), list(ckpt["history"])
        state = dict(ckpt["data_state"])
        if state["world_size"] != info.world_size:
            # Per-rank orders depend on the world size: continue at the next epoch boundary.
            stream.set_epoch(int(state["epoch"]) + (1 if state["consumed"] else 0))
        else:
            state["rank"] = info.rank
            stream.load_state_dict(state)
    core = model
    if info.world_size > 1:
        model = torch.nn.parallel.DistributedDataParallel(
            model, device_ids=[info.local_rank] if device.type == "cuda" else None,
            find_unused_parameters=True,
        )  # fmt: skip
    per_rank = tc.batch_size // info.world_size
    loader = make_loader(
        stream, per_rank, tc.num_workers, collate_fn=partial(collate, config=model_config)
    )
    run_dir.mkdir(parents=True, exist_ok=True)
    if info.is_main:
        (run_dir / "config.json").write_text(
            json.dumps(
                {
                    "model": to_dict(model_config),
                    "train": to_dict(tc),
                    "dataset_version": cache.version_id,
                },
                indent=1,
            )
        )

    steps_per_epoch = math.ceil(len(stream) / per_rank)
    total = tc.epochs * steps_per_epoch
    if tc.max_steps is not None:
        total = min(total, tc.max_steps)
    rep.on_start(total, step)
    t_start = time.perf_counter()
    budget_s = None if tc.max_minutes is None else tc.max_minutes * 60
    stopped = False

    def checkpoint(name: str) -> None:
        if not info.is_main:
            return
        payload = {
            "format": "ftgn-checkpoint", "ftgn_version": ftgn.__version__,
            "model_config": to_dict(model_config), "train_config": to_dict(tc),
            "epoch": stream.epoch, "step": step, "data_state": stream.state_dict(),
            "dataset_version": cache.version_id, "history": history,
            "model": core.state_dict(), "optimizer": optimizer.state_dict(),
        }  # fmt: skip
        path = run_dir / name
        save_checkpoint(path, payload)
        rep.on_checkpoint(path)

    bf16 = tc.precision == "bf16"
    model.train()
    while stream.epoch < tc.epochs and not stopped:
        epoch = stream.epoch
        for group in optimizer.param_groups:
            group["lr"] = tc.lr_at(epoch)
        t0, seen, sums = time.perf_counter(), 0, {}
        for batch in loader:
            batch = batch.to(device)
            with torch.autocast(device.type, dtype=torch.bfloat16, enabled=bf16):
                out = model(batch)
                losses = core.loss(batch, out)
            optimizer.zero_grad(set_to_none=True)
            losses["total"].backward()
            optimizer.step()
            step += 1
            seen += batch.batch_size
            for k, v in losses.items():
                sums[k] = sums.get(k, 0.0) + float(v.detach())
            if on_step_hook:
                on_step_hook(core, step)
            if step % tc.log_every == 0 or step == total:
                n_logged = step % tc.log_every or tc.log_every
                rep.on_step(StepInfo(
                    epoch=epoch, step=step, losses=mean_over_ranks(sums, n_logged, info, device),
                    scenes_per_s=seen * info.world_size / (time.perf_counter() - t0),
                    progress=step / max(total, 1),
                ))  # fmt: skip
                sums = {}
            out_of_time = budget_s is not None and any_rank(
                time.perf_counter() - t_start > budget_s, info
            )  # every rank stops at the same step, or the others wait in all-reduce forever
            if (tc.max_steps is not None and step >= tc.max_steps) or out_of_time:
                stopped = True
                break
        epoch_done = stream.epoch > epoch
        if (
            epoch_done
            and val_cache is not None
            and info.is_main
            and ((epoch + 1) % tc.val_every == 0 or epoch + 1 == tc.epochs or stopped)
        ):
            metrics = evaluate(core, val_cache, batch_size=tc.batch_size, device=str(device),
                               max_scenes=tc.val_max_scenes)  # fmt: skip
            history.append({"epoch": epoch, "step": step, **metrics})
            rep.on_eval(epoch, metrics)
        checkpoint("last.pt")
        if epoch_done and epoch + 1 == tc.epochs:
            checkpoint(f"epoch-{epoch:03d}.pt")
    if (
        stopped
        and val_cache is not None
        and info.is_main
        and (not history or history[-1]["step"] != step)
    ):
        metrics = evaluate(core, val_cache, batch_size=tc.batch_size, device=str(device),
                           max_scenes=tc.val_max_scenes)  # fmt: skip
        history.append({"epoch": stream.epoch, "step": step, **metrics})
        rep.on_eval(stream.epoch, metrics)
        checkpoint("last.pt")
    if info.is_main:
        (run_dir / "history.json").write_text(json.dumps(history, indent=1))
    if info.world_size > 1:
        dist.barrier()
    return TrainResult(run_dir=run_dir, epoch=stream.epoch, step=step,
                       finished=stream.epoch >= tc.epochs, history=history)  # fmt: skip


def _overrides(tc: TrainConfig, ckpt: dict[str, Any]) -> dict[str, Any]:
    """On resume only the stopping rules and worker count may change; the recipe may not."""
    keep = ("max_steps", "max_minutes", "num_workers", "threads", "log_every", "epochs")
    return {k: getattr(tc, k) for k in keep}


__all__ = [
    "DistInfo", "Reporter", "StepInfo", "TrainConfig", "TrainResult", "load_checkpoint",
    "model_from_checkpoint", "save_checkpoint", "setup_distributed", "train",
]  # fmt: skip
