"""``ftgn-prep verify``: prove a cache version is intact before training on it."""

from __future__ import annotations

import time
from typing import Annotated

import typer

from ftgn.cli.common import cli_errors, console
from ftgn.pipeline.cache.verify import check_cache


@cli_errors
def verify(
    root: Annotated[
        str, typer.Argument(help="Cache root or version folder: a path or a URL (s3://, ...).")
    ],
) -> None:
    """Check the manifest, every shard's checksums, decoding and offsets; exit 1 on any problem."""
    t0 = time.perf_counter()
    report = check_cache(root)
    for w in report.warnings:
        console.print(f"[yellow]warning:[/] {w}", highlight=False, soft_wrap=True)
    for p in report.problems:
        console.print(f"[red]problem:[/] {p}", highlight=False, soft_wrap=True)
    name = report.version.name if report.version else root
    if report.problems:
        console.print(f"[bold red]{len(report.problems)} problem(s)[/] in {name}", highlight=False)
        raise typer.Exit(1)
    console.print(
        f"[bold green]ok[/] {name}: {report.shards} shards, {report.scenes} scenes verified in "
        f"{time.perf_counter() - t0:.1f} s",
        highlight=False,
    )
