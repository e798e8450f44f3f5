"""``ftgn runs``: the runs under a folder, one row each (what they are and how far they got)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich import box
from rich.table import Table

from ftgn.cli.exit_codes import cli_errors
from ftgn.cli.terminal import console
from ftgn.errors import ConfigError
from ftgn.modeling.run.listing import find_runs

COLUMNS = (("run", "left"), ("row", "right"), ("H", "right"), ("lr", "right"),
           ("batch", "right"), ("prec", "left"), ("steps", "right"), ("val minFDE₆", "right"),
           ("at", "right"), ("dataset", "left"), ("config", "left"), ("written (UTC)", "left"))  # fmt: skip
WIDE = 110
"""Terminal columns from which every column shows; a narrower one drops :data:`NARROW_DROPS`."""
NARROW_DROPS = ("prec", "config", "written (UTC)")


@cli_errors
def runs_command(
    folder: Annotated[Path, typer.Argument(help="A run folder or a folder of runs.")],
) -> None:
    """List the runs under FOLDER: Table 1 row, width, lr, batch, precision, steps, best val
    minFDE₆ and its step, dataset version, config hash, when last written."""
    if not folder.is_dir():
        raise ConfigError("not found or not a folder; expected a folder of runs", path=folder)
    found = find_runs(folder)
    if not found:
        raise ConfigError("holds no runs (no config.json of ftgn train below it)", path=folder)
    wide = console.width >= WIDE
    table = Table(title=f"runs under {folder}", box=box.SIMPLE_HEAD, pad_edge=False)
    for name, justify in COLUMNS if wide else [c for c in COLUMNS if c[0] not in NARROW_DROPS]:
        # names and ids are never cut: a narrow terminal wraps the other columns instead
        keep = name in ("run", "config", "dataset")
        table.add_column(name, justify=justify, no_wrap=keep)  # type: ignore[arg-type]
    for r in found:
        rel = r.path.relative_to(folder).as_posix() if r.path != folder else r.path.name
        best = "-" if r.best_min_fde is None else f"{r.best_min_fde:.3f}"
        cells = {"run": rel, "row": r.row, "H": str(r.hidden or "-"),
                 "lr": f"{r.lr:g}" if r.lr else "-", "batch": str(r.batch_size or "-"),
                 "prec": r.precision, "steps": str(r.steps), "val minFDE₆": best,
                 "at": "-" if r.best_step is None else str(r.best_step),
                 "dataset": r.dataset_version[:12 if wide else 8], "config": r.config_hash[:8],
                 "written (UTC)": r.date}  # fmt: skip
        table.add_row(*(cells[c.header] for c in table.columns))  # type: ignore[index]
    console.print(table)
