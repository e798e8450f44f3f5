"""``ftgn eval``: Argoverse metrics of a checkpoint on a cache split, next to constant velocity."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer

from ftgn.cli.common import cli_errors, console
from ftgn.cli.ftgn.shared import SHOWN, SHOWN_AV2, AllowOtherVersion, metrics_table, open_trained
from ftgn.modeling.evaluate import constant_velocity_metrics, evaluate, metric_set_of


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
    """Score a checkpoint with minADE/minFDE/MR/brier-minFDE (K = 6, 2 m; AV2 caches: AV2's rules, K = 1 too)."""
    run = open_trained(checkpoint, cache, split, allow_other_version=allow_other_version)
    av2 = metric_set_of(run.data) == "av2"
    rows = {"FTGN": evaluate(run.model, run.data, batch_size=batch_size, max_scenes=max_scenes)}
    if baseline:
        rows["constant velocity (K=1)"] = constant_velocity_metrics(run.data, max_scenes=max_scenes)
    if json_out:
        typer.echo(json.dumps(rows, indent=1))
    else:
        scenes = min(len(run.data), max_scenes or len(run.data))
        rules = " (Argoverse 2 rules: 6 s, K = 6 and 1, miss > 2 m)" if av2 else ""
        title = f"{split}: {scenes} scenes{rules}"
        console.print(metrics_table(title, rows, SHOWN_AV2 if av2 else SHOWN))
