"""``ftgn-prep synth``: realistic demo data in the exact Argoverse 1 release layout."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeRemainingColumn

from ftgn.cli.common import cli_errors, console


@cli_errors
def synth(
    out: Annotated[
        Path, typer.Argument(help="Output folder (map_files/, train/, val/, test_obs/).")
    ],
    scenes: Annotated[int, typer.Option(help="Number of sequences over all splits.")] = 1000,
    seed: Annotated[
        int, typer.Option(help="Random seed; the same seed gives identical files.")
    ] = 0,
) -> None:
    """Write synthetic Argoverse 1 forecasting CSVs and vector maps."""
    from ftgn.pipeline.av1.synth import SynthConfig, write_dataset

    config = SynthConfig(scenes=scenes, seed=seed)
    with Progress(
        "[progress.description]{task.description}", BarColumn(), MofNCompleteColumn(),
        TimeRemainingColumn(), console=console, transient=True,
    ) as bar:  # fmt: skip
        task = bar.add_task("synth", total=scenes)
        summary = write_dataset(out, config, progress=lambda n: bar.advance(task, n))
    console.print(f"[green]wrote[/] {scenes} sequences to {out}")
    console.print(summary)
