"""``ftgn info``: parameter counts of the model and of every Table 1 row, against the spec."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.table import Table

from ftgn.cli.exit_codes import cli_errors
from ftgn.cli.ftgn.config_files import build_configs
from ftgn.cli.ftgn.trained import AllowOtherVersion, naming_checkpoint, open_trained
from ftgn.cli.terminal import console
from ftgn.errors import ConfigError
from ftgn.modeling.checkpoints import load_checkpoint, model_from_checkpoint
from ftgn.modeling.diagnostics import node_spread
from ftgn.modeling.evaluate import eval_loader
from ftgn.modeling.model import FTGN, TABLE1_ROWS, build_model, count_parameters
from ftgn.pipeline.cache.read.split_reader import CacheSplit

SPEC_TOTAL = 1_859_587
"""FTGN_SPEC §6.1: the official full model (endpoint_source = both, H = 128)."""
SPREAD_SCENES = 64
"""Scenes (one batch) the node spread is measured on unless --max-scenes says."""


@cli_errors
def info(
    config: Annotated[
        Path | None, typer.Option(help='JSON {"model": {...}}.', show_default="none")
    ] = None,
    row: Annotated[
        int | None,
        typer.Option(
            min=min(TABLE1_ROWS),
            max=max(TABLE1_ROWS),
            help="Table 1 preset.",
            show_default="the full model, row 7",
        ),
    ] = None,
    checkpoint: Annotated[
        Path | None,
        typer.Option(help="A trained model instead of a config.", show_default="none"),
    ] = None,
    cache: Annotated[
        str | None,
        typer.Option(
            metavar="ROOT",
            help="With --checkpoint: also measure the node spread per temporal step.",
            show_default="none",
        ),
    ] = None,
    split: Annotated[str, typer.Option(help="Split for --cache.")] = "val",
    max_scenes: Annotated[
        int | None,
        typer.Option(
            min=1,
            help="The first N scenes of the split (one batch) for the node spread.",
            show_default=str(SPREAD_SCENES),
        ),
    ] = None,
    allow_other_version: AllowOtherVersion = False,
) -> None:
    """Print the parameter count per module and per Table 1 row; with a checkpoint and a cache,
    how distinct the temporal graph keeps a scene's nodes at every step."""
    if cache is not None and checkpoint is None:
        raise ConfigError("--cache needs --checkpoint", field="cache")
    data: CacheSplit | None = None
    if checkpoint is not None and cache is not None:
        run = open_trained(checkpoint, cache, split, allow_other_version=allow_other_version)
        model, data = run.model, run.data
    elif checkpoint is not None:
        ckpt = load_checkpoint(checkpoint)
        with naming_checkpoint(checkpoint):
            model = model_from_checkpoint(ckpt)
    else:
        model = build_model(build_configs(config, row=row)[0])
    table = Table(title="FTGN parameters")
    table.add_column("module")
    table.add_column("parameters", justify="right")
    for name, child in model.named_children():
        table.add_row(name, f"{count_parameters(child):,}")
    total = count_parameters(model)
    table.add_row("[bold]total[/]", f"[bold]{total:,}[/]")
    console.print(table)
    console.print(
        f"official implementation (FTGN_SPEC §6.1): {SPEC_TOTAL:,} → difference {total - SPEC_TOTAL:+,}"
    )
    rows = Table(title="Table 1 rows")
    for col in ("row", "tg", "seq", "scene", "goal pred", "goal loss", "parameters"):
        rows.add_column(col, justify="right")
    for r, cfg in TABLE1_ROWS.items():
        flags = [
            "x" if getattr(cfg, f) else ""
            for f in ("tg", "seq_memory", "scene_memory", "goal_pred", "goal_loss")
        ]
        rows.add_row(str(r), *flags, f"{count_parameters(build_model(cfg)):,}")
    console.print(rows)
    if data is not None:
        console.print(spread_table(model, data, max_scenes or SPREAD_SCENES))


def spread_table(model: FTGN, data: CacheSplit, scenes: int) -> Table:
    """``node_spread`` (ftgn.modeling.diagnostics) of the first ``scenes`` scenes of a split."""
    split = data.split
    batch = next(iter(eval_loader(data, model.config, batch_size=scenes)))
    table = Table(
        title=f"temporal graph: node spread, {batch.batch_size} {split} scenes "
        f"(0 = every node of a scene is the same vector)"
    )
    for col in ("step", "mean node norm", "spread"):
        table.add_column(col, justify="right")
    for r in node_spread(model, batch):
        table.add_row(r.step, f"{r.norm:.2f}", f"{r.spread:.3f}")
    return table
