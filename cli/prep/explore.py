"""``ftgn-prep explore``: one cached scene as a self-contained HTML page to play in a browser."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from ftgn.cli.exit_codes import cli_errors
from ftgn.cli.options import CacheToRead, cache_option, cache_to_read
from ftgn.cli.prep.render import find_scene
from ftgn.cli.terminal import console
from ftgn.modeling.report.scene_facts import scene_rows
from ftgn.pipeline.cache.index.scene_index import index_table
from ftgn.pipeline.explorer.page import (
    DEFAULT_STEP_FRAMES,
    scene_payload,
    with_blocks,
    write_explorer,
)

StepFrames = Annotated[
    int,
    typer.Option(min=1, help="Observed frames one temporal-graph step merges (the model's "
                 "time_split_size): the page draws the edges of the frame and, lighter, of its step."),
]  # fmt: skip


@cli_errors
def explore(
    scene: Annotated[str, typer.Option(help="Scene id, or an index into --split.")],
    cache: CacheToRead = None,
    out: Annotated[
        Path | None, typer.Option(help="HTML page to write.", show_default="scene-<id>.html")
    ] = None,
    split: Annotated[
        str | None, typer.Option(help="Split to look in.", show_default="val first, then all")
    ] = None,
    step_frames: StepFrames = DEFAULT_STEP_FRAMES,
) -> None:
    """Write one cached scene as a self-contained HTML page to play in a browser: a time slider
    over its observed steps and future, agents and lanes, each frame's temporal edges, the scene's
    facts and slices."""
    location = cache_to_read(cache_option(cache, "ftgn-prep explore"))
    data, i = find_scene(location, scene, split)
    record = data.scene(i)
    facts, slices = scene_rows(record, i, index_table(data.store, data.manifest),
                               data.config.scene.frame_period_s)  # fmt: skip
    payload = with_blocks(
        scene_payload(record, dt_s=data.config.scene.frame_period_s, step_frames=step_frames),
        facts=facts,
        slices=slices,
    )
    path = write_explorer(out or Path(f"scene-{record.scene_id}.html"), payload)
    console.print(
        f"[green]wrote[/] {path} ({data.split} scene {i}, id {record.scene_id}, "
        f"{path.stat().st_size / 1e3:.0f} kB)",
        highlight=False,
    )
