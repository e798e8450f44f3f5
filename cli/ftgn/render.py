"""``ftgn render``: a cached scene with the model's K predictions and their probabilities."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import numpy as np
import torch
import typer

from ftgn.cli.exit_codes import cli_errors
from ftgn.cli.ftgn.trained import AllowOtherVersion, open_trained
from ftgn.cli.options import Radius, WholeScene
from ftgn.cli.terminal import console
from ftgn.errors import ConfigError
from ftgn.modeling.collate import Sample, collate
from ftgn.pipeline.cache.read.split_reader import CacheSplit
from ftgn.pipeline.render import render_scene
from ftgn.pipeline.vectors import vectorize


def scene_index(data: CacheSplit, scene: str) -> int:
    """The index of scene id ``scene`` in ``data``; failing that, ``scene`` read as an index."""
    try:
        return data.index_of(scene)
    except KeyError:
        if scene.isdigit() and int(scene) < len(data):
            return int(scene)
    raise ConfigError(
        f"no scene with id {scene!r} (nor index, if a number) in split {data.split!r}",
        field="scene",
    )


@cli_errors
def render_command(
    checkpoint: Annotated[Path, typer.Option(help="Checkpoint (.pt).")],
    cache: Annotated[
        str, typer.Option(metavar="ROOT", help="Cache root or version folder: a path or a URL.")
    ],
    scene: Annotated[str, typer.Option(help="Scene id, or an index into the split.")],
    out: Annotated[Path, typer.Option(help="Output PNG.")],
    split: Annotated[str, typer.Option(help="Split to look in.")] = "val",
    radius: Radius = None,
    whole_scene: WholeScene = False,
    allow_other_version: AllowOtherVersion = False,
) -> None:
    """Draw one scene with the K predicted trajectories, framed on the AGENT."""
    run = open_trained(checkpoint, cache, split, allow_other_version=allow_other_version)
    model, data = run.model, run.data
    record = data.scene(scene_index(data, scene))
    batch = collate([Sample(record, vectorize(record), record.future_xy)], model.config)
    with torch.no_grad():
        output = model(batch)
    preds = output.trajectories[0].numpy().astype(np.float64)
    probs = output.probabilities[0].double().numpy()
    render_scene(
        record,
        out,
        predictions=preds,
        probabilities=probs,
        title=f"{split} {record.scene_id}: {model.config.num_modes} predictions",
        radius=radius,
        whole_scene=whole_scene,
    )
    console.print(f"[green]wrote[/] {out}")
