"""``ftgn predict``: K city-frame trajectories per scene in the benchmark's submission file.

The file follows the dataset: the Argoverse 1 forecasting-competition h5 (``--out *.h5``) for AV1
caches, the Argoverse 2 single-agent challenge parquet (``--out *.parquet``) for AV2 caches, with
the scenario id and focal track id each scene keeps in the shard. ``--format`` overrides.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import numpy as np
import numpy.typing as npt
import typer

from ftgn.cli.exit_codes import cli_errors
from ftgn.cli.ftgn.trained import AllowOtherVersion, open_trained
from ftgn.cli.options import cache_to_read
from ftgn.cli.terminal import console
from ftgn.errors import ConfigError
from ftgn.modeling.evaluate import EVAL_BATCH_SIZE, predict
from ftgn.modeling.export import write_forecasting_h5
from ftgn.modeling.export_av2 import FUTURE_STEPS as AV2_STEPS
from ftgn.modeling.export_av2 import write_av2_submission
from ftgn.pipeline.cache.read.split_reader import open_manifest

SUBMISSION_SUFFIX = {"av1": ".h5", "av2": ".parquet"}
"""Submission format → the suffix its file must have."""
FORMATS = ("auto", *SUBMISSION_SUFFIX)


def submission_format(cache: str, wanted: str) -> str:
    """``wanted``, or for ``auto`` the format of the cache (read before any model runs)."""
    if wanted not in FORMATS:
        raise ConfigError(f"--format {wanted!r}; expected one of {list(FORMATS)}", field="format")
    if wanted != "auto":
        return wanted
    _, manifest = open_manifest(cache_to_read(cache))
    return "av2" if manifest.get("format") == "av2" else "av1"


def check_out(out: Path, fmt: str, *, overwrite: bool = False) -> None:
    suffix = SUBMISSION_SUFFIX[fmt]
    if out.suffix != suffix:
        what = "Argoverse 2 challenge parquet" if fmt == "av2" else "Argoverse 1 forecasting h5"
        raise ConfigError(
            f"the {fmt} submission is the {what}: --out must end in {suffix}", path=out
        )
    if out.is_dir():
        raise ConfigError(f"is a folder; expected the {suffix} file to write", path=out)
    if out.exists() and not overwrite:
        raise ConfigError("exists; pass --overwrite to replace it", path=out)


@cli_errors
def predict_command(
    checkpoint: Annotated[Path, typer.Option(help="Checkpoint (.pt).")],
    cache: Annotated[
        str, typer.Option(metavar="ROOT", help="Cache root or version folder: a path or a URL.")
    ],
    out: Annotated[Path, typer.Option(help="Output file: .h5 (AV1) or .parquet (AV2).")],
    split: Annotated[str, typer.Option(help="Split to predict (test included).")] = "test",
    format: Annotated[
        str,
        typer.Option(
            "--format",
            help="Submission format: av1 (forecasting h5), av2 (challenge parquet), or auto: the cache's dataset.",
        ),
    ] = "auto",
    batch_size: Annotated[int, typer.Option(min=1, help="Scenes per batch.")] = EVAL_BATCH_SIZE,
    max_scenes: Annotated[
        int | None,
        typer.Option(min=1, help="Exactly the first N scenes of the split.", show_default="all"),
    ] = None,
    allow_other_version: AllowOtherVersion = False,
    overwrite: Annotated[
        bool, typer.Option("--overwrite", help="Replace --out if it exists.")
    ] = False,
) -> None:
    """Write the benchmark submission file for a split (AV1 h5 or AV2 parquet)."""
    fmt = submission_format(cache, format)
    check_out(out, fmt, overwrite=overwrite)
    run = open_trained(checkpoint, cache, split, allow_other_version=allow_other_version)
    steps = run.model.config.future_steps
    if fmt == "av2" and steps != AV2_STEPS:
        raise ConfigError(
            f"the model predicts {steps} future steps; the Argoverse 2 challenge scores "
            f"{AV2_STEPS}",
            path=checkpoint,
        )
    trajectories: dict[int | str, npt.NDArray[np.float64]] = {}
    probabilities: dict[int | str, npt.NDArray[np.float64]] = {}
    for p in predict(run.model, run.data, batch_size=batch_size, max_scenes=max_scenes):
        for i, sid in enumerate(p.scene_ids):
            if max_scenes is not None and len(trajectories) >= max_scenes:
                break
            trajectories[sid] = p.trajectories[i]
            probabilities[sid] = p.probabilities[i]
    if fmt == "av2":
        # Predictions come in cache order: scene i's focal track is its first agent's track.
        focal = {
            str(sid): run.data.scene(i).agent_track_id[0] for i, sid in enumerate(trajectories)
        }
        path = write_av2_submission(
            out,
            {str(k): v for k, v in trajectories.items()},
            {str(k): v for k, v in probabilities.items()},
            focal,
        )
    else:
        path = write_forecasting_h5(out.parent, trajectories, probabilities, filename=out.stem)
    console.print(
        f"[green]wrote[/] {len(trajectories)} scenes × {run.model.config.num_modes} trajectories to {path} ({fmt})"
    )
