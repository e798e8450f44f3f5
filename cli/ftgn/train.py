"""``ftgn train``: stream a cache and train FTGN, with rich progress and metric tables."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Annotated

import typer

from ftgn.cli.common import cli_errors, console
from ftgn.cli.ftgn import launch
from ftgn.cli.ftgn.configs import build_configs
from ftgn.cli.ftgn.shared import AllowOtherVersion, RichReporter
from ftgn.modeling.steps import scene_steps
from ftgn.modeling.train import train as run_train
from ftgn.pipeline.cache.reader import open_cache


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
    allow_other_version: AllowOtherVersion = False,
    nproc: Annotated[
        int, typer.Option(help="DDP processes on this machine (re-runs itself under torchrun).")
    ] = 1,
) -> None:
    """Train FTGN (or a Table 1 variant) on a cache split; the model's observed and future steps
    are the cache's unless the config file sets them."""
    model_cfg, train_cfg = build_configs(
        config,
        row=row,
        steps=scene_steps(open_cache(cache, split)),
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
