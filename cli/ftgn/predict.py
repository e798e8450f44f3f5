"""``ftgn predict``: K city-frame trajectories per sequence in the competition's h5 layout."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import numpy as np
import numpy.typing as npt
import typer

from ftgn.cli.common import cache_to_read, cli_errors, console
from ftgn.cli.ftgn.shared import AllowOtherVersion, open_trained
from ftgn.errors import ConfigError
from ftgn.modeling.evaluate import predict
from ftgn.modeling.export import write_forecasting_h5
from ftgn.pipeline.cache.reader import open_manifest

H5_FORMATS = ("av1",)
"""Cache formats whose scene ids the Argoverse 1 h5 can hold (integer sequence ids)."""


def check_h5_format(cache: str) -> None:
    """The h5 stores integer sequence ids: an Argoverse 2 cache (UUID scenario ids) is refused,
    by name, before any model runs."""
    version, manifest = open_manifest(cache_to_read(cache))
    fmt = str(manifest.get("format", "av1"))
    if fmt not in H5_FORMATS:
        raise ConfigError(
            f"this cache is Argoverse 2 (format {fmt!r}, UUID scenario ids); predict writes the "
            "Argoverse 1 forecasting h5, which needs integer sequence ids: there is no Argoverse "
            "2 submission writer yet",
            path=version.where(),
        )


@cli_errors
def predict_command(
    checkpoint: Annotated[Path, typer.Option(help="Checkpoint (.pt).")],
    cache: Annotated[
        str, typer.Option(metavar="ROOT", help="Cache root or version folder: a path or a URL.")
    ],
    out: Annotated[Path, typer.Option(help="Output .h5 file.")],
    split: Annotated[str, typer.Option(help="Split to predict (test included).")] = "test",
    batch_size: Annotated[int, typer.Option(min=1, help="Scenes per batch.")] = 64,
    max_scenes: Annotated[
        int | None,
        typer.Option(min=1, help="Exactly the first N scenes of the split.", show_default="all"),
    ] = None,
    allow_other_version: AllowOtherVersion = False,
) -> None:
    """Write the Argoverse 1 forecasting-competition h5 file for a split."""
    if out.suffix != ".h5":
        raise ConfigError("output must end in .h5", path=out)
    if out.is_dir():
        raise ConfigError("is a folder; expected the .h5 file to write", path=out)
    check_h5_format(cache)
    run = open_trained(checkpoint, cache, split, allow_other_version=allow_other_version)
    trajectories: dict[int | str, npt.NDArray[np.float64]] = {}
    probabilities: dict[int | str, npt.NDArray[np.float64]] = {}
    for p in predict(run.model, run.data, batch_size=batch_size, max_scenes=max_scenes):
        for i, sid in enumerate(p.scene_ids):
            if max_scenes is not None and len(trajectories) >= max_scenes:
                break
            trajectories[sid] = p.trajectories[i]
            probabilities[sid] = p.probabilities[i]
    path = write_forecasting_h5(out.parent, trajectories, probabilities, filename=out.stem)
    console.print(
        f"[green]wrote[/] {len(trajectories)} sequences × {run.model.config.num_modes} trajectories to {path}"
    )
