"""``ftgn train``: stream a cache and train FTGN, with rich progress and metric tables."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Annotated

import typer
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)
from rich.table import Table

from ftgn.cli.common import cli_errors, console
from ftgn.cli.ftgn import launch
from ftgn.cli.ftgn.configs import build_configs
from ftgn.modeling.train import Reporter, StepInfo
from ftgn.modeling.train import train as run_train

SHOWN = ("minADE", "minFDE", "MR", "brier-minFDE")


def metrics_table(title: str, rows: dict[str, dict[str, float]]) -> Table:
    table = Table(title=title)
    table.add_column("model")
    for k in SHOWN:
        table.add_column(f"{k}₆" if k != "MR" else "MR₆", justify="right")
    for name, m in rows.items():
        table.add_row(name, *(f"{m[k]:.3f}" if k in m else "—" for k in SHOWN))
    return table


class RichReporter(Reporter):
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
        self.task = None

    def on_start(self, total_steps: int, done_steps: int) -> None:
        self.task = self.progress.add_task(
            "steps", total=total_steps, completed=done_steps, info=""
        )
        self.progress.start()

    def on_step(self, info: StepInfo) -> None:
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


@cli_errors
def train(
    cache: Annotated[
        str,
        typer.Option(help="Cache root or version folder: a path or a URL (file://, s3://, gs://)."),
    ],
    out: Annotated[Path, typer.Option(help="Run folder (checkpoints, config, history).")],
    split: Annotated[str, typer.Option(help="Training split.")] = "train",
    val_split: Annotated[str | None, typer.Option(help="Validation split ('' for none).")] = "val",
    config: Annotated[
        Path | None, typer.Option(help='JSON {"model": {...}, "train": {...}}.')
    ] = None,
    row: Annotated[int | None, typer.Option(help="Preset of the paper's Table 1 row 1..7.")] = None,
    epochs: Annotated[int | None, typer.Option()] = None,
    batch_size: Annotated[int | None, typer.Option()] = None,
    lr: Annotated[float | None, typer.Option()] = None,
    hidden: Annotated[int | None, typer.Option(help="Model width H.")] = None,
    workers: Annotated[int | None, typer.Option(help="DataLoader workers.")] = None,
    max_minutes: Annotated[
        float | None, typer.Option(help="Stop (resumably) after this long.")
    ] = None,
    max_steps: Annotated[
        int | None, typer.Option(help="Stop (resumably) after this many steps.")
    ] = None,
    val_every: Annotated[int | None, typer.Option(help="Validate every N epochs.")] = None,
    val_max_scenes: Annotated[
        int | None, typer.Option(help="Validate on the first N scenes only.")
    ] = None,
    threads: Annotated[int | None, typer.Option(help="torch threads.")] = None,
    precision: Annotated[
        str | None, typer.Option(help="fp32 or bf16 (autocast; for GPUs).")
    ] = None,
    resume: Annotated[Path | None, typer.Option(help="Checkpoint to continue from.")] = None,
    allow_other_version: Annotated[
        bool, typer.Option(help="Resume on a cache of another version.")
    ] = False,
    nproc: Annotated[
        int, typer.Option(help="DDP processes on this machine (re-runs itself under torchrun).")
    ] = 1,
) -> None:
    """Train FTGN (or a Table 1 variant) on a cache split."""
    model_cfg, train_cfg = build_configs(
        config,
        row=row,
        model={"hidden": hidden},
        train={
            "epochs": epochs,
            "batch_size": batch_size,
            "lr": lr,
            "num_workers": workers,
            "max_minutes": max_minutes,
            "max_steps": max_steps,
            "val_every": val_every,
            "val_max_scenes": val_max_scenes,
            "threads": threads,
            "precision": precision,
        },
    )
    if nproc > 1 and not launch.under_torchrun():
        raise typer.Exit(launch.relaunch(nproc))
    reporter = RichReporter()
    try:
        result = run_train(
            cache_root=cache,
            split=split,
            val_split=val_split or None,
            run_dir=out,
            model_config=model_cfg,
            train_config=train_cfg,
            resume=resume,
            allow_other_version=allow_other_version,
            reporter=reporter,
        )
    finally:
        reporter.stop()
    if int(os.environ.get("RANK", "0")) != 0:
        return
    state = "finished" if result.finished else "stopped (resume with --resume RUN/last.pt)"
    console.print(
        f"[green]{state}[/] at epoch {result.epoch}, step {result.step}; checkpoint {out / 'last.pt'}"
    )
