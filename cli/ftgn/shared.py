"""What the ``ftgn`` commands share, so that no command imports another: the metrics table, the
progress bars, and a checkpoint opened with its model on a cache split of its dataset version."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TaskID,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)
from rich.table import Table

from ftgn.cli.common import console
from ftgn.modeling.checkpoints import check_dataset_version, load_checkpoint, model_from_checkpoint
from ftgn.modeling.model import FTGN
from ftgn.modeling.progress import Reporter, StepInfo
from ftgn.pipeline.cache.reader import CacheSplit, open_cache

SHOWN = ("minADE", "minFDE", "MR", "brier-minFDE")
"""The metrics every table shows (K = 6, 2 m), in this order."""

AllowOtherVersion = Annotated[
    bool,
    typer.Option(
        help="Use the checkpoint with a cache of another dataset version than it was trained on."
    ),
]
"""``--allow-other-version``: one meaning for every command that pairs a checkpoint and a cache."""


def metric_cells(metrics: Mapping[str, float], keys: tuple[str, ...] = SHOWN) -> list[str]:
    """``keys`` of ``metrics`` to 3 decimals, "—" for the ones it lacks (K = 1 has no brier)."""
    return [f"{metrics[k]:.3f}" if k in metrics else "—" for k in keys]


def metrics_table(title: str, rows: Mapping[str, Mapping[str, float]]) -> Table:
    """One row of :data:`SHOWN` metrics per model."""
    table = Table(title=title)
    table.add_column("model")
    for k in SHOWN:
        table.add_column(f"{k}₆" if k != "MR" else "MR₆", justify="right")
    for name, m in rows.items():
        table.add_row(name, *metric_cells(m))
    return table


@dataclass(frozen=True)
class Trained:
    """A checkpoint, its model (eval mode, CPU) and the cache split it is used with."""

    checkpoint: dict[str, Any]
    model: FTGN
    data: CacheSplit


def open_trained(
    checkpoint: Path, cache: str | Path, split: str, *, allow_other_version: bool
) -> Trained:
    """Load ``checkpoint`` and open ``split`` of ``cache``, refusing a cache of another dataset
    version unless ``allow_other_version``
    (:func:`~ftgn.modeling.checkpoints.check_dataset_version`)."""
    ckpt = load_checkpoint(checkpoint)
    data = open_cache(cache, split)
    check_dataset_version(ckpt, data, allow_other_version=allow_other_version)
    return Trained(checkpoint=ckpt, model=model_from_checkpoint(ckpt).eval(), data=data)


class RichReporter(Reporter):
    """Training progress as a rich bar with the latest losses; a metrics table per validation."""

    def __init__(self) -> None:
        self.progress = Progress(
            TextColumn("[progress.description]{task.description}"),
            BarColumn(),
            MofNCompleteColumn(),
            TextColumn("{task.fields[info]}"),
            TimeElapsedColumn(),
            TimeRemainingColumn(),
            console=console,
        )
        self.task: TaskID | None = None

    def on_start(self, total_steps: int, done_steps: int) -> None:
        self.task = self.progress.add_task(
            "steps", total=total_steps, completed=done_steps, info=""
        )
        self.progress.start()

    def on_step(self, info: StepInfo) -> None:
        if self.task is None:
            return
        loss = " ".join(f"{k} {v:.3f}" for k, v in info.losses.items())
        self.progress.update(
            self.task,
            completed=info.step,
            info=f"epoch {info.epoch} | {loss} | {info.scenes_per_s:.0f} scenes/s",
        )

    def on_eval(self, epoch: int, metrics: dict[str, float]) -> None:
        self.progress.console.print(
            metrics_table(f"validation after epoch {epoch}", {"FTGN": metrics})
        )

    def stop(self) -> None:
        self.progress.stop()
