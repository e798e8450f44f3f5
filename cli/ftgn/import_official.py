"""``ftgn import-official``: an official FTGN checkpoint (gorkaydemir/FTGN ``epochN.pt``) as an
ftgn checkpoint that eval, predict, render, info and ``train --init-from`` read."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from ftgn.cli.exit_codes import cli_errors
from ftgn.cli.ftgn.config_files import build_configs
from ftgn.cli.options import cache_to_read
from ftgn.cli.terminal import console
from ftgn.errors import ConfigError
from ftgn.modeling.checkpoints import save_checkpoint
from ftgn.modeling.model import TABLE1_ROWS
from ftgn.modeling.official import OFFICIAL_DATASET, imported_checkpoint
from ftgn.pipeline.cache.read.split_reader import open_manifest

OFFICIAL_ROWS = (6, 7)
"""The rows the official code builds: its model always has the goal heads (rows 1-5 use a
regression head of ftgn's, §6.2)."""


@cli_errors
def import_official(
    source: Annotated[
        Path, typer.Argument(help="Official checkpoint (epochN.pt, DDP or not) or state dict.")
    ],
    out: Annotated[Path, typer.Option(help="The ftgn checkpoint (.pt) to write.")],
    row: Annotated[
        int,
        typer.Option(
            min=min(TABLE1_ROWS),
            max=max(TABLE1_ROWS),
            help="Table 1 row the official run trained (6 or 7: the official model has the goal heads).",
        ),
    ] = 7,
    config: Annotated[
        Path | None,
        typer.Option(
            help='JSON {"model": {...}} for official runs with other flags (e.g. endpoint_source).',
            show_default="none",
        ),
    ] = None,
    cache: Annotated[
        str | None,
        typer.Option(
            metavar="ROOT",
            help="Record this cache's dataset version: eval and predict on it then need no --allow-other-version.",
            show_default=f"none ({OFFICIAL_DATASET!r})",
        ),
    ] = None,
    overwrite: Annotated[
        bool, typer.Option("--overwrite", help="Replace the file that --out names.")
    ] = False,
) -> None:
    """Convert official FTGN weights to an ftgn checkpoint: by name (every tensor mapped, none
    left over, shapes checked), written to --out."""
    if row not in OFFICIAL_ROWS:
        raise ConfigError(
            f"row {row}: the official model always has the goal heads, so it is row 6 or 7",
            field="row",
        )
    if not source.exists():
        raise ConfigError("checkpoint not found", path=source)
    if source.is_dir():
        raise ConfigError("is a folder; expected the official checkpoint file", path=source)
    if out.is_dir():
        raise ConfigError("is a folder; expected the checkpoint file to write", path=out)
    if out.exists() and out.resolve() == source.resolve():
        raise ConfigError("is the source file; write the ftgn checkpoint elsewhere", path=out)
    if out.exists() and not overwrite:
        raise ConfigError("exists already; pass --overwrite to replace it", path=out)
    version = OFFICIAL_DATASET
    if cache is not None:
        version = str(open_manifest(cache_to_read(cache))[1]["version_id"])
    model_cfg, _ = build_configs(config, row=row)
    payload = imported_checkpoint(source, model_cfg, dataset_version=version)
    out.parent.mkdir(parents=True, exist_ok=True)
    save_checkpoint(out, payload)
    n = len(payload["model"])
    params = sum(t.numel() for t in payload["model"].values())
    epoch = payload["source"]["epoch"]
    console.print(
        f"[green]imported[/] {n} tensors ({params:,} parameters) of {source}"
        f"{f' (official epoch {epoch})' if epoch is not None else ''} as Table 1 row {row} "
        f"→ {out}",
        highlight=False,
        soft_wrap=True,
    )
    if cache is None:
        console.print(
            f"dataset version {OFFICIAL_DATASET!r}: pass --allow-other-version to eval or "
            "predict on an ftgn cache, or import again with --cache ROOT",
            highlight=False,
            soft_wrap=True,
        )
