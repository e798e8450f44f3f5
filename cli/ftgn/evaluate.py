"""``ftgn eval``: Argoverse metrics of a checkpoint on a cache split, next to constant velocity."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer

from ftgn.cli.common import cli_errors, console
from ftgn.cli.ftgn.train import metrics_table
from ftgn.errors import VersionMismatchError
from ftgn.modeling.evaluate import constant_velocity_metrics, evaluate
from ftgn.modeling.train import load_checkpoint, model_from_checkpoint
from ftgn.pipeline.cache.reader import open_cache


@cli_errors
def eval_command(
    checkpoint: Annotated[Path, typer.Option(help="Checkpoint (.pt) written by ftgn train.")],
    cache: Annotated[str, typer.Option(help="Cache root or version folder: a path or a URL.")],
    split: Annotated[str, typer.Option(help="Split with ground truth.")] = "val",
    batch_size: Annotated[int, typer.Option()] = 64,
    max_scenes: Annotated[int | None, typer.Option(help="Only the first N scenes.")] = None,
    baseline: Annotated[bool, typer.Option(help="Also score constant velocity.")] = True,
    json_out: Annotated[
        bool, typer.Option("--json", help="Print JSON instead of a table.")
    ] = False,
    allow_other_version: Annotated[
        bool, typer.Option(help="Evaluate on a cache of another version.")
    ] = False,
) -> None:
    """Score a checkpoint with minADE/minFDE/MR/brier-minFDE (K = 6, 2 m)."""
    ckpt = load_checkpoint(checkpoint)
    data = open_cache(cache, split)
    if ckpt["dataset_version"] != data.version_id and not allow_other_version:
        raise VersionMismatchError(
            f"checkpoint was trained on version {ckpt['dataset_version'][:16]}, cache is "
            f"{data.version_id[:16]}; pass --allow-other-version to evaluate anyway",
            path=data.root,
        )
    model = model_from_checkpoint(ckpt)
    rows = {"FTGN": evaluate(model, data, batch_size=batch_size, max_scenes=max_scenes)}
    if baseline:
        rows["constant velocity (K=1)"] = constant_velocity_metrics(
            data, future_steps=model.config.future_steps, max_scenes=max_scenes
        )
    if json_out:
        typer.echo(json.dumps(rows, indent=1))
    else:
        console.print(
            metrics_table(f"{split}: {min(len(data), max_scenes or len(data))} scenes", rows)
        )
