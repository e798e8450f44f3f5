"""What the ``ftgn`` commands share, so that no command imports another: the metrics table, the
progress bars, and a checkpoint opened with its model on a cache split of its dataset version."""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TaskID,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)
from rich.table import Column, Table

from ftgn.cli.options import cache_to_read
from ftgn.cli.terminal import PlainLog, console, interactive
from ftgn.errors import CheckpointError, ConfigError
from ftgn.modeling.checkpoints import check_dataset_version, load_checkpoint, model_from_checkpoint
from ftgn.modeling.model import FTGN
from ftgn.modeling.progress import Reporter, StepInfo
from ftgn.pipeline.cache.read.split_reader import CacheSplit, open_manifest

SHOWN = ("minADE", "minFDE", "MR", "brier-minFDE")
"""The metrics every table shows (K = 6, 2 m), in this order."""
SHOWN_AV2 = (*SHOWN, "minADE1", "minFDE1", "MR1")
"""An Argoverse 2 table adds the leaderboard's K = 1 metrics."""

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


def metrics_table(
    title: str, rows: Mapping[str, Mapping[str, float]], keys: tuple[str, ...] = SHOWN
) -> Table:
    """One row of ``keys`` metrics per model (K = 6 unless the key ends in 1)."""
    table = Table(title=title)
    table.add_column("model")
    for k in keys:
        label = f"{k[:-1]}₁" if k.endswith("1") else f"{k}₆"
        table.add_column(label, justify="right")
    for name, m in rows.items():
        table.add_row(name, *metric_cells(m, keys))
    return table


@dataclass(frozen=True)
class Trained:
    """A checkpoint, its model (eval mode, CPU) and the cache split it is used with."""

    checkpoint: dict[str, Any]
    model: FTGN
    data: CacheSplit


def open_split(cache: str | Path, split: str) -> CacheSplit:
    """``split`` of a cache that must be there (:func:`~ftgn.cli.options.cache_to_read`); a split
    the version lacks is a bad option value (exit 2)."""
    version, manifest = open_manifest(cache_to_read(str(cache)))
    check_split(manifest, split)
    return CacheSplit(version, manifest, split)


def check_split(manifest: dict[str, Any], split: str, option: str = "split") -> None:
    if split not in manifest["splits"]:
        raise ConfigError(
            f"no split {split!r}; this version has {sorted(manifest['splits'])}", field=option
        )


def open_trained(
    checkpoint: Path, cache: str | Path, split: str, *, allow_other_version: bool
) -> Trained:
    """Load ``checkpoint`` and open ``split`` of ``cache``, refusing a cache of another dataset
    version unless ``allow_other_version``
    (:func:`~ftgn.modeling.checkpoints.check_dataset_version`)."""
    ckpt = load_checkpoint(checkpoint)
    data = open_split(cache, split)
    with naming_checkpoint(checkpoint):
        check_dataset_version(ckpt, data, allow_other_version=allow_other_version)
        model = model_from_checkpoint(ckpt).eval()
    return Trained(checkpoint=ckpt, model=model, data=data)


@contextmanager
def naming_checkpoint(path: Path | None) -> Iterator[None]:
    """A :class:`CheckpointError` about a loaded checkpoint's content names its file."""
    try:
        yield
    except CheckpointError as exc:
        if exc.path is not None or path is None:
            raise
        raise CheckpointError(exc.reason, path=path) from None


def loss_text(losses: Mapping[str, float]) -> str:
    return " ".join(f"{k} {v:.3f}" for k, v in losses.items())


class RichReporter(Reporter):
    """Training progress on a terminal: a rich bar with the latest losses; a metrics table per
    validation."""

    def __init__(self, out: Console | None = None) -> None:
        # The step count and the times never shrink; the losses text is cut first (a narrow
        # terminal showed neither bar nor count nor ETA when it came before them).
        fixed = Column(no_wrap=True)
        self.progress = Progress(
            BarColumn(bar_width=16),
            MofNCompleteColumn(table_column=fixed),
            TimeElapsedColumn(table_column=fixed),
            TextColumn("ETA", table_column=fixed),
            TimeRemainingColumn(table_column=fixed),
            TextColumn("{task.fields[info]}",
                       table_column=Column(no_wrap=True, overflow="ellipsis", ratio=1)),
            console=out or console,
        )  # fmt: skip
        self.task: TaskID | None = None

    def on_start(self, total_steps: int, done_steps: int) -> None:
        self.task = self.progress.add_task(
            "steps", total=total_steps, completed=done_steps, info=""
        )
        self.progress.start()

    def on_step(self, info: StepInfo) -> None:
        if self.task is None:
            return
        losses = loss_text(info.losses)
        if self.progress.console.width < WIDE_PROGRESS and "total" in info.losses:
            losses = f"loss {info.losses['total']:.3f}"  # the sum only, on a narrow terminal
        self.progress.update(
            self.task,
            completed=info.step,
            info=f"epoch {info.epoch} | {losses} | {info.scenes_per_s:.0f} scenes/s",
        )

    def on_eval(self, epoch: int, metrics: dict[str, float]) -> None:
        self.progress.console.print(
            metrics_table(f"validation after epoch {epoch}", {"FTGN": metrics})
        )

    def stop(self) -> None:
        self.progress.stop()


WIDE_PROGRESS = 120
"""Terminal columns from which the progress line shows every loss term, not their sum only."""


class PlainReporter(Reporter):
    """Training progress for a log (nohup, a batch scheduler, CI): a plain line at a fixed
    interval (:data:`~ftgn.cli.terminal.PLAIN_LOG_INTERVAL_S`) with the step, epoch, losses,
    scenes/s and ETA, and one line per validation; nothing is redrawn or cut."""

    def __init__(self, out: Console | None = None) -> None:
        self.out = out or console
        self.log: PlainLog | None = None

    def on_start(self, total_steps: int, done_steps: int) -> None:
        self.log = PlainLog(self.out, total_steps, done_steps, unit="step")
        self.out.print(
            f"training: step {done_steps} of {total_steps}", highlight=False, soft_wrap=True
        )

    def on_step(self, info: StepInfo) -> None:
        if self.log is not None:
            self.log.line(info.step, f"epoch {info.epoch}", loss_text(info.losses),
                          f"{info.scenes_per_s:.0f} scenes/s")  # fmt: skip

    def on_eval(self, epoch: int, metrics: dict[str, float]) -> None:
        cells = " ".join(f"{k} {v}" for k, v in zip(SHOWN, metric_cells(metrics), strict=True))
        self.out.print(f"validation after epoch {epoch}: {cells}", highlight=False, soft_wrap=True)

    def stop(self) -> None: ...


def make_reporter(out: Console | None = None) -> RichReporter | PlainReporter:
    """Rich bars on a terminal, plain log lines anywhere else."""
    out = out or console
    return RichReporter(out) if interactive(out) else PlainReporter(out)
