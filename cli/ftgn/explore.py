"""``ftgn explore``: one cached scene with the model's K predictions as a page to play in a
browser."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from ftgn.cli.exit_codes import cli_errors
from ftgn.cli.ftgn.trained import AllowOtherVersion, open_trained
from ftgn.cli.prep.render import find_scene
from ftgn.cli.terminal import console
from ftgn.modeling.evaluate import metric_set_of
from ftgn.modeling.report.explore_predictions import model_page


@cli_errors
def explore_command(
    checkpoint: Annotated[Path, typer.Option(help="Checkpoint (.pt).")],
    cache: Annotated[
        str, typer.Option(metavar="ROOT", help="Cache root or version folder: a path or a URL.")
    ],
    scene: Annotated[str, typer.Option(help="Scene id, or an index into the split.")],
    out: Annotated[
        Path | None, typer.Option(help="HTML page to write.", show_default="scene-<id>.html")
    ] = None,
    split: Annotated[str, typer.Option(help="Split to look in.")] = "val",
    allow_other_version: AllowOtherVersion = False,
) -> None:
    """Write one scene with the K predicted trajectories as a self-contained HTML page to play in
    a browser: their probabilities, the ground truth and the scene's minADE₆, minFDE₆ and MR₆
    beside constant velocity."""
    run = open_trained(checkpoint, cache, split, allow_other_version=allow_other_version)
    _, i = find_scene(run.data.store, scene, split)
    record_id = run.data.scene(i).scene_id
    name = f"{checkpoint.parent.name}/{checkpoint.name}"
    path, block = model_page(run.model, name, run.data, i, out or Path(f"scene-{record_id}.html"),
                             rules=metric_set_of(run.data))  # fmt: skip
    metrics = block["metrics"].get(name, {})
    scores = ", ".join(f"{k}₆ {metrics[k]:.3f}" for k in ("minADE", "minFDE", "MR")
                       if metrics.get(k) is not None)  # fmt: skip
    console.print(
        f"[green]wrote[/] {path} ({split} scene {i}, id {record_id}"
        f"{', ' + scores if scores else ''}; {path.stat().st_size / 1e3:.0f} kB)",
        highlight=False,
    )
