"""``ftgn info``: parameter counts of the model and of every Table 1 row, against the spec."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.table import Table

from ftgn.cli.common import cli_errors, console
from ftgn.cli.ftgn.configs import build_configs
from ftgn.modeling.model import TABLE1_ROWS, build_model, count_parameters

SPEC_TOTAL = 1_859_587
"""FTGN_SPEC §6.1: the official full model (endpoint_source = both, H = 128)."""


@cli_errors
def info(
    config: Annotated[Path | None, typer.Option(help='JSON {"model": {...}}.')] = None,
    row: Annotated[int | None, typer.Option(help="Table 1 preset.")] = None,
) -> None:
    """Print the parameter count per module and per Table 1 row."""
    model_cfg, _ = build_configs(config, row=row)
    model = build_model(model_cfg)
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
