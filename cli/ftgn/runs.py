"""``ftgn runs``: the runs under a folder, one row each (what they are and how far they got)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.table import Table

from ftgn.cli.common import cli_errors, console
from ftgn.errors import ConfigError
from ftgn.modeling.runs import find_runs


@cli_errors
def runs_command(
    folder: Annotated[Path, typer.Argument(help="A run folder or a folder of runs.")],
) -> None:
    """List the runs under FOLDER: Table 1 row, config hash, dataset version, steps, best val."""
    if not folder.is_dir():
        raise ConfigError("not found or not a folder; expected a folder of runs", path=folder)
    found = find_runs(folder)
    if not found:
        raise ConfigError("holds no runs (no config.json of ftgn train below it)", path=folder)
    table = Table(title=f"runs under {folder}")
    for name, justify in (("run", "left"), ("row", "right"), ("config", "left"),
                          ("dataset version", "left"), ("steps", "right"),
                          ("best val minFDE (m)", "right"), ("at step", "right")):  # fmt: skip
        # ids are never cut: a narrow terminal wraps the other columns instead
        ids = name in ("config", "dataset version")
        table.add_column(name, justify=justify, no_wrap=ids, min_width=16 if ids else None)  # type: ignore[arg-type]
    for r in found:
        rel = r.path.relative_to(folder).as_posix() if r.path != folder else r.path.name
        best = "-" if r.best_min_fde is None else f"{r.best_min_fde:.3f}"
        table.add_row(rel, r.row, r.config_hash[:12], r.dataset_version[:16], str(r.steps), best,
                      "-" if r.best_step is None else str(r.best_step))  # fmt: skip
    console.print(table)
