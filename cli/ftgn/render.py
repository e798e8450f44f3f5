"""``ftgn render``: a cached scene with the model's K predictions and their probabilities."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import numpy as np
import torch
import typer

from ftgn.cli.common import cli_errors, console
from ftgn.modeling.collate import Sample, collate
from ftgn.modeling.train import load_checkpoint, model_from_checkpoint
from ftgn.pipeline.cache.reader import open_cache
from ftgn.pipeline.render import render_scene
from ftgn.pipeline.vectors import vectorize


@cli_errors
def render_command(
    checkpoint: Annotated[Path, typer.Option(help="Checkpoint (.pt).")],
    cache: Annotated[str, typer.Option(help="Cache root or version folder: a path or a URL.")],
    scene: Annotated[str, typer.Option(help="Scene id, or an index into the split.")],
    out: Annotated[Path, typer.Option(help="Output PNG.")],
    split: Annotated[str, typer.Option()] = "val",
) -> None:
    """Draw one scene with the K predicted trajectories."""
    model = model_from_checkpoint(load_checkpoint(checkpoint)).eval()
    data = open_cache(cache, split)
    try:
        index = data.index_of(scene)
    except KeyError:
        if not scene.isdigit():
            raise
        index = int(scene)
    record = data.scene(index)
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
    )
    console.print(f"[green]wrote[/] {out}")
