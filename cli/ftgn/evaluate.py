"""``ftgn eval``: Argoverse metrics of a checkpoint on a cache split, next to constant velocity."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer

from ftgn.cli.common import cli_errors, console
from ftgn.cli.ftgn.shared import AllowOtherVersion, metrics_table, open_trained
from ftgn.modeling.evaluate import constant_velocity_metrics, evaluate


@cli_errors
def eval_command(
    checkpoint: Annotated[Path, typer.Option(help="Checkpoint (.pt) written by ftgn train.")],
    cache: Annotated[
        str, typer.Option(metavar="ROOT", help="Cache root or version folder: a path or a URL.")
    ],
    split: Annotated[str, typer.Option(help="Split with ground truth.")] = "val",
    batch_size: Annotated[int, typer.Option(min=1, help="Scenes per batch.")] = 64,
    max_scenes: Annotated[
        int | None,
        typer.Option(min=1, help="Exactly the first N scenes of the split.", show_default="all"),
    ] = None,
    baseline: Annotated[bool, typer.Option(help="Also score constant velocity.")] = True,
    json_out: Annotated[
        bool, typer.Option("--json", help="Print JSON instead of a table.")
    ] = False,
    allow_other_version: AllowOtherVersion = False,
) -> None:
    """Score a checkpoint with minADE/minFDE/MR/brier-minFDE (K = 6, 2 m)."""
    run = open_trained(checkpoint, cache, split, allow_other_version=allow_other_version)
    rows = {"FTGN": evaluate(run.model, run.data, batch_size=batch_size, max_scenes=max_scenes)}
    if baseline:
        rows["constant velocity (K=1)"] = constant_velocity_metrics(run.data, max_scenes=max_scenes)
    if json_out:
        typer.echo(json.dumps(rows, indent=1))
    else:
        scenes = min(len(run.data), max_scenes or len(run.data))
        console.print(metrics_table(f"{split}: {scenes} scenes", rows))
