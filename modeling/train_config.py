"""The training recipe: one frozen record, built once in the CLI, saved in every checkpoint."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Literal

from ftgn.errors import ConfigError
from ftgn.pipeline.config import from_dict

if TYPE_CHECKING:
    import torch

PRECISIONS = ("fp32", "bf16", "fp64")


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
    checkpoint_every: int | None = None
    """Also write ``last.pt`` every N steps (default: at each epoch end and at a stop only)."""
    max_steps: int | None = None
    """Stop (with a resumable checkpoint) after this many optimizer steps in total."""
    max_minutes: float | None = None
    """Stop (with a resumable checkpoint) after this much wall time in this invocation."""
    threads: int | None = None
    """torch intra-op threads (default: torch's choice)."""
    recompute_memory: bool = False
    """Recompute the scene-memory encoder in backward instead of holding its activations
    (:meth:`FTGN.recompute_memory`): the same weights, less memory, a slower step."""
    precision: Literal["fp32", "bf16", "fp64"] = "fp32"
    """bf16: forward and backward on bf16 copies of the fp32 weights, made once a step
    (:mod:`ftgn.modeling.model.bf16`); the weights, gradients, loss, optimizer, checkpoints
    and validation stay fp32. For CPUs with bf16 instructions (``avx512_bf16``, ``amx_bf16``;
    elsewhere torch emulates bf16 arithmetic) and GPUs (not yet measured on one).
    fp64: weights, batches and optimizer in float64, so that the same run gives the same
    metrics on every CPU kind (float32 rounding differs between kernel sets, and 200 steps
    grow it to a few percent of minFDE; in float64 it stays near 1e-10); ``make demo`` trains so."""

    def __post_init__(self) -> None:
        for name in ("epochs", "batch_size", "val_every", "log_every"):
            if getattr(self, name) < 1:
                raise ConfigError(f"{name} must be >= 1", field=name)
        if self.checkpoint_every is not None and self.checkpoint_every < 1:
            raise ConfigError("checkpoint_every must be >= 1", field="checkpoint_every")
        if self.lr <= 0:
            raise ConfigError("lr must be > 0", field="lr")
        if self.precision not in PRECISIONS:
            raise ConfigError(
                f"precision must be one of {', '.join(PRECISIONS)}, got {self.precision!r}",
                field="precision",
            )

    @property
    def dtype(self) -> torch.dtype:
        """The weights' and batches' float type."""
        import torch  # here: the config is read without torch (``ftgn runs``, ``repro``)

        return torch.float64 if self.precision == "fp64" else torch.float32

    def lr_at(self, epoch: int) -> float:
        return self.lr * self.lr_gamma ** sum(epoch >= m for m in self.lr_milestones)


RESUME_MAY_CHANGE = (
    "max_steps", "max_minutes", "num_workers", "threads", "log_every", "epochs",
    "checkpoint_every", "recompute_memory",
)  # fmt: skip
"""On resume only the stopping rules, the epoch count, the worker count, the logging and
checkpoint schedules and the memory-for-time trade may change (none changes the trained
weights); the recipe is the checkpoint's."""


def resumed_config(saved: dict[str, Any], given: TrainConfig) -> TrainConfig:
    """The checkpoint's recipe ``saved`` with ``given``'s :data:`RESUME_MAY_CHANGE` fields."""
    return from_dict(TrainConfig, {**saved, **{k: getattr(given, k) for k in RESUME_MAY_CHANGE}})
