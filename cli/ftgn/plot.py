"""``ftgn plot``: a run's loss and validation curves as a PNG (no TensorBoard needed)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from ftgn.cli.exit_codes import cli_errors
from ftgn.cli.terminal import console
from ftgn.errors import ConfigError
from ftgn.modeling.curves import plot_run


@cli_errors
def plot_command(
    run: Annotated[Path, typer.Argument(help="Run folder (what ftgn train --out wrote).")],
    out: Annotated[
        Path | None, typer.Option(help="PNG to write.", show_default="RUN/curves.png")
    ] = None,
) -> None:
    """Training losses per step and every validation's minADE/minFDE/MR, from RUN/metrics.jsonl."""
    if not run.is_dir():
        raise ConfigError("not found or not a folder; expected a run folder", path=run)
    path = plot_run(run, out or run / "curves.png")
    console.print(f"wrote {path}", highlight=False, soft_wrap=True)
