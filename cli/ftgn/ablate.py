"""``ftgn ablate``: train and score the rows of the paper's Table 1 on one cache."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer
from rich.table import Table

from ftgn.cli.common import cli_errors, console
from ftgn.cli.ftgn.configs import build_configs, replace
from ftgn.cli.ftgn.shared import SHOWN, RichReporter, metric_cells, open_trained
from ftgn.modeling.evaluate import constant_velocity_metrics, evaluate
from ftgn.modeling.steps import scene_steps
from ftgn.modeling.train import train
from ftgn.pipeline.cache.reader import open_cache

PAPER_TABLE1 = {
    1: ("—", 0.81, 1.32, 0.15, 1.94), 2: ("TG", 0.75, 1.18, 0.12, 1.81),
    3: ("TG+Seq", 0.76, 1.19, 0.13, 1.82), 4: ("TG+Scene", 0.75, 1.15, 0.12, 1.78),
    5: ("TG+Seq+Scene", 0.74, 1.14, 0.12, 1.77), 6: ("+Goal Pred.", 0.74, 1.12, 0.12, 1.73),
    7: ("+Goal Loss (full)", 0.73, 1.08, 0.10, 1.68),
}  # fmt: skip
"""Table 1 of the paper (Argoverse 1 validation, K = 6): row → (components, minADE, minFDE,
MR, brier-minFDE), the columns of :data:`~ftgn.cli.ftgn.shared.SHOWN`."""


@cli_errors
def ablate(
    cache: Annotated[Path, typer.Option(help="Cache root or version folder.")],
    out: Annotated[Path, typer.Option(help="Folder for one run per row and ablation.json.")],
    rows: Annotated[str, typer.Option(help="Comma-separated Table 1 rows.")] = "1,2,3,4,5,6,7",
    config: Annotated[
        Path | None, typer.Option(help='JSON {"model": {...}, "train": {...}} shared by all rows.')
    ] = None,
    epochs: Annotated[int | None, typer.Option()] = None,
    max_minutes: Annotated[float | None, typer.Option(help="Training budget per row.")] = None,
    max_steps: Annotated[int | None, typer.Option(help="Training steps per row.")] = None,
    batch_size: Annotated[int | None, typer.Option()] = None,
    hidden: Annotated[int | None, typer.Option()] = None,
    workers: Annotated[int | None, typer.Option()] = None,
    val_max_scenes: Annotated[
        int | None, typer.Option(help="Score the first N val scenes.")
    ] = None,
) -> None:
    """Train each Table 1 row with the same recipe, score it on val, print the table."""
    wanted = [int(r) for r in rows.split(",") if r.strip()]
    val = open_cache(cache, "val")
    results: dict[str, dict[str, float]] = {
        "constant velocity": constant_velocity_metrics(val, max_scenes=val_max_scenes)
    }
    steps = scene_steps(open_cache(cache, "train"))
    for row in wanted:
        model_cfg, train_cfg = build_configs(config, row=row, steps=steps, model={"hidden": hidden})
        train_cfg = replace(train_cfg, epochs=epochs, max_minutes=max_minutes, max_steps=max_steps,
                            batch_size=batch_size, num_workers=workers, val_every=10**6)  # fmt: skip
        run = out / f"row-{row}"
        console.print(f"[bold]Table 1 row {row}[/] ({PAPER_TABLE1[row][0]}) → {run}")
        reporter = RichReporter()
        try:
            train(cache_root=cache, split="train", val_split=None, run_dir=run,
                  model_config=model_cfg, train_config=train_cfg, reporter=reporter)  # fmt: skip
        finally:
            reporter.stop()
        trained = open_trained(run / "last.pt", cache, "val", allow_other_version=False)
        results[f"row {row}"] = evaluate(trained.model, trained.data, max_scenes=val_max_scenes)
        (out / "ablation.json").write_text(json.dumps(results, indent=1))
    table = Table(
        title=f"Table 1 on {cache} (val, {min(len(val), val_max_scenes or len(val))} scenes) | paper (Argoverse 1 val)"
    )
    for name in ("row", "components"):
        table.add_column(name)
    for k in SHOWN:
        table.add_column(k, justify="right")
    for k in SHOWN:
        table.add_column(f"paper {k}", justify="right", style="dim")
    table.add_row("CV", "constant velocity", *metric_cells(results["constant velocity"]),
                  *["—", "", "", ""])  # fmt: skip
    for row in wanted:
        components, *paper = PAPER_TABLE1[row]
        table.add_row(str(row), components, *metric_cells(results[f"row {row}"]),
                      *(f"{v:.2f}" for v in paper))  # fmt: skip
    console.print(table)
    console.print(f"saved to {out / 'ablation.json'}")
