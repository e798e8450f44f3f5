"""``ftgn predict``: K city-frame trajectories per sequence in the competition's h5 layout."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from ftgn.cli.common import cli_errors, console
from ftgn.errors import ConfigError
from ftgn.modeling.evaluate import predict
from ftgn.modeling.export import write_forecasting_h5
from ftgn.modeling.train import load_checkpoint, model_from_checkpoint
from ftgn.pipeline.cache.reader import open_cache


@cli_errors
def predict_command(
    checkpoint: Annotated[Path, typer.Option(help="Checkpoint (.pt).")],
    cache: Annotated[str, typer.Option(help="Cache root or version folder: a path or a URL.")],
    out: Annotated[Path, typer.Option(help="Output .h5 file.")],
    split: Annotated[str, typer.Option(help="Split to predict (test included).")] = "test",
    batch_size: Annotated[int, typer.Option()] = 64,
) -> None:
    """Write the Argoverse 1 forecasting-competition h5 file for a split."""
    if out.suffix != ".h5":
        raise ConfigError("output must end in .h5", path=out)
    model = model_from_checkpoint(load_checkpoint(checkpoint))
    data = open_cache(cache, split)
    trajectories, probabilities = {}, {}
    for p in predict(model, data, batch_size=batch_size):
        for i, sid in enumerate(p.scene_ids):
            trajectories[sid] = p.trajectories[i]
            probabilities[sid] = p.probabilities[i]
    path = write_forecasting_h5(out.parent, trajectories, probabilities, filename=out.stem)
    console.print(
        f"[green]wrote[/] {len(trajectories)} sequences × {model.config.num_modes} trajectories to {path}"
    )
