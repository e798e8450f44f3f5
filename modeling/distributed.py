"""DDP from torchrun's environment, and the few collectives the training loop needs.

Every helper here is a no-op in a single process. The collectives must be called by every rank at
the same step (each all-reduce waits for all of them), which the loop guarantees by deciding them
from the step count alone, or from :func:`any_rank`.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import torch
import torch.distributed as dist
from torch import nn


@dataclass(frozen=True)
class DistInfo:
    rank: int = 0
    world_size: int = 1
    local_rank: int = 0

    @property
    def is_main(self) -> bool:
        """Rank 0 alone reports, validates and writes the run folder."""
        return self.rank == 0

    @property
    def distributed(self) -> bool:
        return self.world_size > 1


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


def device_for(info: DistInfo) -> torch.device:
    """This rank's GPU when there is one, else the CPU."""
    if torch.cuda.is_available():
        return torch.device(f"cuda:{info.local_rank}")
    return torch.device("cpu")


def wrap_model(model: nn.Module, info: DistInfo, device: torch.device) -> nn.Module:
    """``model`` under DDP when distributed. ``find_unused_parameters``: some parameters take
    no part in a forward pass (e.g. the official code's unused key biases, ``key_bias``)."""
    if not info.distributed:
        return model
    return nn.parallel.DistributedDataParallel(
        model, device_ids=[info.local_rank] if device.type == "cuda" else None,
        find_unused_parameters=True,
    )  # fmt: skip


def any_rank(flag: bool, info: DistInfo) -> bool:
    """True on every rank when ``flag`` is true on any (one small all-reduce when distributed)."""
    if not info.distributed:
        return flag
    t = torch.tensor([int(flag)], device=device_for(info))
    dist.all_reduce(t, op=dist.ReduceOp.MAX)
    return bool(t.item())


def mean_over_ranks(
    sums: dict[str, float], steps: int, info: DistInfo, device: torch.device
) -> dict[str, float]:
    """Per-step means over the last ``steps`` steps and every rank (the global batch), so rank 0
    logs what the whole job optimizes, not its own shard. Every rank must call it."""
    names = list(sums)  # the same order on every rank: the loss dict's
    t = torch.tensor([sums[k] for k in names], dtype=torch.float64, device=device)
    if info.distributed:
        dist.all_reduce(t)
    return {k: float(v) for k, v in zip(names, t / (steps * info.world_size), strict=True)}


def barrier(info: DistInfo) -> None:
    """Wait for every rank (the end of a run: rank 0 may still be writing)."""
    if info.distributed:
        dist.barrier()
