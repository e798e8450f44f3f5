"""``ftgn-prep index``: give an existing version (or view) its scene index."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from ftgn.cli.exit_codes import cli_errors
from ftgn.cli.options import cache_to_read
from ftgn.cli.terminal import console
from ftgn.errors import ConfigError
from ftgn.pipeline.cache.index.scene_index import ensure_index


@cli_errors
def index(
    cache: Annotated[
        str,
        typer.Option(
            help="Cache root (its LATEST version) or a version or view folder; a local path."
        ),
    ],
    raw: Annotated[
        Path | None,
        typer.Option(
            help="The raw release the version was built from: also record each input's hash (checked against the manifest), so that `diff` can tell changed inputs.",
            show_default="none",
        ),
    ] = None,
    threads: Annotated[
        int, typer.Option(min=1, help="Threads that hash the raw inputs (with --raw).")
    ] = 4,
) -> None:
    """Write the version's scene index (index.parquet) and record it in the manifest, unless it
    has an intact one; builds since the index was introduced write it themselves."""
    if raw is not None and not raw.is_dir():
        raise ConfigError("raw data folder not found (expected a folder)", path=raw)
    report = ensure_index(cache_to_read(cache), raw=raw, workers=threads)
    state = "up to date" if report.up_to_date else "wrote"
    hashes = "with" if report.hashed else "without"
    console.print(
        f"[green]{state}[/] {report.version / 'index.parquet'}: {report.scenes} scenes, "
        f"{report.rows - report.scenes} quarantined inputs, {hashes} input hashes",
        highlight=False,
    )
