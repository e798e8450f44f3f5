"""What the training loop reports, and the running loss window behind each log line.

The loop computes; a :class:`Reporter` (the CLI's draws rich progress bars) only listens. Rank 0
alone gets the real reporter; the loss it logs is the mean over every rank (the global batch).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import torch
from torch import Tensor

from ftgn.modeling.distributed import DistInfo, mean_over_ranks


@dataclass(frozen=True, kw_only=True)
class StepInfo:
    epoch: int
    step: int
    losses: dict[str, float]
    """Per-step means since the previous log line, over every rank."""
    scenes_per_s: float
    """Training throughput of the whole job since the previous log line (or the epoch start)."""
    progress: float
    """Fraction of this invocation's planned work that is done (for an ETA)."""


class Reporter:
    """Hooks for progress output (the CLI draws rich bars); the defaults print nothing."""

    def on_start(self, total_steps: int, done_steps: int) -> None: ...
    def on_step(self, info: StepInfo) -> None: ...
    def on_eval(self, epoch: int, metrics: dict[str, float]) -> None: ...
    def on_checkpoint(self, path: Path) -> None: ...


class LossWindow:
    """Loss sums, steps and scenes since the last log line (this rank's)."""

    def __init__(self) -> None:
        self.sums: dict[str, float] = {}
        self.steps = 0
        self.restart_clock()

    def restart_clock(self) -> None:
        """Measure throughput from now on (the loop calls it at each epoch start, so validation
        and checkpoint writes do not count as training time)."""
        self.scenes, self.t0 = 0, time.perf_counter()

    def add(self, losses: dict[str, Tensor], scenes: int) -> None:
        for k, v in losses.items():
            self.sums[k] = self.sums.get(k, 0.0) + float(v.detach())
        self.steps += 1
        self.scenes += scenes

    def flush(self, info: DistInfo, device: torch.device) -> tuple[dict[str, float], float]:
        """(per-step loss means over the window and every rank, job scenes/s); then empty.
        A collective: every rank calls it at the same step."""
        means = mean_over_ranks(self.sums, self.steps, info, device)
        rate = self.scenes * info.world_size / max(time.perf_counter() - self.t0, 1e-9)
        self.sums, self.steps = {}, 0
        self.restart_clock()
        return means, rate
