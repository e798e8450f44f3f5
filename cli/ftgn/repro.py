"""``ftgn repro``: re-run a run's first steps and say "identical" or where it first diverges."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from ftgn.cli.exit_codes import cli_errors
from ftgn.cli.options import cache_to_read
from ftgn.cli.terminal import console
from ftgn.modeling.repro import repro


@cli_errors
def repro_command(
    run: Annotated[Path, typer.Argument(help="Run folder (what ftgn train --out wrote).")],
    steps: Annotated[
        int | None,
        typer.Option(min=1, help="Re-run the first K steps.", show_default="all recorded"),
    ] = None,
    cache: Annotated[
        str | None,
        typer.Option(
            metavar="ROOT", help="Cache root instead of the run's own.", show_default="the run's"
        ),
    ] = None,
    threads: Annotated[
        int | None,
        typer.Option(
            min=1,
            help="torch threads instead of the run's own (another thread count "
            "may change the bits).",
            show_default="the run's",
        ),
    ] = None,
    workers: Annotated[
        int | None,
        typer.Option(
            min=0, help="DataLoader workers (never changes the bits).", show_default="the run's"
        ),
    ] = None,
) -> None:
    """Re-run the first steps of RUN from its own config and cache; exit 1 when they differ."""
    result = repro(
        run,
        steps=steps,
        cache=None if cache is None else cache_to_read(cache),
        threads=threads,
        num_workers=workers,
    )
    where = f"{result.steps} steps, {result.threads or 'default'} threads"
    if result.divergence is None:
        console.print(f"identical ({where})", highlight=False)
        return
    d = result.divergence
    console.print(f"diverges at step {d.step}: {d.what} ({where})", highlight=False)
    raise typer.Exit(1)
