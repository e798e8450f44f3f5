"""``ftgn predict``: K city-frame trajectories per sequence in the competition's h5 layout."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import numpy as np
import numpy.typing as npt
import typer

from ftgn.cli.common import cli_errors, console
from ftgn.cli.ftgn.shared import AllowOtherVersion, open_trained
from ftgn.errors import ConfigError
from ftgn.modeling.evaluate import predict
from ftgn.modeling.export import write_forecasting_h5


@cli_errors
def predict_command(
    checkpoint: Annotated[Path, typer.Option(help="Checkpoint (.pt).")],
    cache: Annotated[str, typer.Option(help="Cache root or version folder: a path or a URL.")],
    out: Annotated[Path, typer.Option(help="Output .h5 file.")],
    split: Annotated[str, typer.Option(help="Split to predict (test included).")] = "test",
    batch_size: Annotated[int, typer.Option()] = 64,
    allow_other_version: AllowOtherVersion = False,
) -> None:
    """Write the Argoverse 1 forecasting-competition h5 file for a split."""
    if out.suffix != ".h5":
        raise ConfigError("output must end in .h5", path=out)
    run = open_trained(checkpoint, cache, split, allow_other_version=allow_other_version)
    trajectories: dict[int | str, npt.NDArray[np.float64]] = {}
    probabilities: dict[int | str, npt.NDArray[np.float64]] = {}
    for p in predict(run.model, run.data, batch_size=batch_size):
        for i, sid in enumerate(p.scene_ids):
            trajectories[sid] = p.trajectories[i]
            probabilities[sid] = p.probabilities[i]
    path = write_forecasting_h5(out.parent, trajectories, probabilities, filename=out.stem)
    console.print(
        f"[green]wrote[/] {len(trajectories)} sequences × {run.model.config.num_modes} trajectories to {path}"
    )
