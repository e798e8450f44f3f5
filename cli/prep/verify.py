"""``ftgn-prep verify``: prove a cache version is intact before training on it."""

from __future__ import annotations

import time

import typer

from ftgn.cli.exit_codes import cli_errors
from ftgn.cli.options import CacheToRead, cache_option, cache_to_read
from ftgn.cli.terminal import console, print_error
from ftgn.pipeline.cache.verify.check import check_cache


@cli_errors
def verify(cache: CacheToRead = None) -> None:
    """Check the manifest, every shard's checksums, decoding and offsets; exit 1 on any problem."""
    location = cache_to_read(cache_option(cache, "ftgn-prep verify"))
    t0 = time.perf_counter()
    report = check_cache(location)
    for w in report.warnings:
        console.print(f"[yellow]warning:[/] {w}", highlight=False, soft_wrap=True)
    for p in report.problems:
        console.print(f"[red]problem:[/] {p}", highlight=False, soft_wrap=True)
    name = report.version.name if report.version else location
    if report.problems:
        n = len(report.problems)
        print_error(f"{n} problem{'s' if n > 1 else ''} in {name}")  # the data is bad: exit 1
        raise typer.Exit(1)
    console.print(
        f"[bold green]ok[/] {name}: {report.shards} shards, {report.scenes} scenes verified in "
        f"{time.perf_counter() - t0:.1f} s",
        highlight=False,
    )
