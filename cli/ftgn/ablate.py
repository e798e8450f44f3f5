"""``ftgn ablate``: train and score the rows of the paper's Table 1 on one cache."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer
from rich.table import Table

from ftgn.cli.common import cli_errors, console
from ftgn.cli.ftgn.configs import build_configs, replace
from ftgn.cli.ftgn.shared import SHOWN, make_reporter, metric_cells, open_split, open_trained
from ftgn.errors import ConfigError
from ftgn.modeling.checkpoints import load_checkpoint
from ftgn.modeling.evaluate import constant_velocity_metrics, evaluate
from ftgn.modeling.init_from import DEFAULT_MODULES, InitPlan, plan_init
from ftgn.modeling.model import ModelConfig, build_model
from ftgn.modeling.steps import scene_steps
from ftgn.modeling.train import train
from ftgn.modeling.train_config import TrainConfig

PAPER_TABLE1 = {
    1: ("—", 0.81, 1.32, 0.15, 1.94), 2: ("TG", 0.75, 1.18, 0.12, 1.81),
    3: ("TG+Seq", 0.76, 1.19, 0.13, 1.82), 4: ("TG+Scene", 0.75, 1.15, 0.12, 1.78),
    5: ("TG+Seq+Scene", 0.74, 1.14, 0.12, 1.77), 6: ("+Goal Pred.", 0.74, 1.12, 0.12, 1.73),
    7: ("+Goal Loss (full)", 0.73, 1.08, 0.10, 1.68),
}  # fmt: skip
"""Table 1 of the paper (Argoverse 1 validation, K = 6): row → (components, minADE, minFDE,
MR, brier-minFDE), the columns of :data:`~ftgn.cli.ftgn.shared.SHOWN`."""
TC, MC = TrainConfig(), ModelConfig()
"""What an option falls back to (after the --config file): its defaults show in --help."""


def parse_rows(rows: str) -> list[int]:
    """``--rows 1,7`` → [1, 7]; anything but Table 1 row numbers is a usage error."""
    wanted = []
    for part in (p.strip() for p in rows.split(",")):
        if not part:
            continue
        if not part.isdigit() or int(part) not in PAPER_TABLE1:
            raise ConfigError(
                f"row {part!r}; Table 1 has rows {', '.join(map(str, PAPER_TABLE1))}",
                field="rows",
            )
        wanted.append(int(part))
    if not wanted:
        raise ConfigError("no rows given", field="rows")
    return wanted


@cli_errors
def ablate(
    cache: Annotated[
        str, typer.Option(metavar="ROOT", help="Cache root or version folder: a path or a URL.")
    ],
    out: Annotated[Path, typer.Option(help="Folder for one run per row and ablation.json.")],
    rows: Annotated[str, typer.Option(help="Comma-separated Table 1 rows.")] = "1,2,3,4,5,6,7",
    config: Annotated[
        Path | None,
        typer.Option(
            help='JSON {"model": {...}, "train": {...}} shared by all rows.', show_default="none"
        ),
    ] = None,
    epochs: Annotated[
        int | None, typer.Option(min=1, help="Epochs per row.", show_default=str(TC.epochs))
    ] = None,
    max_minutes: Annotated[
        float | None,
        typer.Option(min=0.0, help="Training budget per row.", show_default="no limit"),
    ] = None,
    max_steps: Annotated[
        int | None,
        typer.Option(min=1, help="Training steps per row.", show_default="no limit"),
    ] = None,
    batch_size: Annotated[
        int | None,
        typer.Option(min=1, help="Global batch (scenes).", show_default=str(TC.batch_size)),
    ] = None,
    hidden: Annotated[
        int | None, typer.Option(min=1, help="Model width H.", show_default=str(MC.hidden))
    ] = None,
    workers: Annotated[
        int | None,
        typer.Option(
            min=0,
            help="DataLoader worker processes; 0 = in this process.",
            show_default=str(TC.num_workers),
        ),
    ] = None,
    val_max_scenes: Annotated[
        int | None,
        typer.Option(min=1, help="Score the first N val scenes.", show_default="all"),
    ] = None,
    overwrite: Annotated[
        bool, typer.Option("--overwrite", help="Replace the runs that --out holds.")
    ] = False,
    two_stage: Annotated[
        bool,
        typer.Option(
            "--two-stage",
            help="The paper's recipe: row 1 first, then every row with a temporal graph starts from row 1's VectorNet.",
        ),
    ] = False,
) -> None:
    """Train each Table 1 row with the same recipe, score it on val, print the table."""
    wanted = parse_rows(rows)
    if two_stage:  # row 1 is the first stage: trained first, and scored with the others
        wanted = [1, *(r for r in wanted if r != 1)]
    if out.exists() and not out.is_dir():
        raise ConfigError("is a file; expected a folder for the runs", path=out)
    val = open_split(cache, "val")
    train_split = open_split(cache, "train")
    results: dict[str, dict[str, float]] = {
        "constant velocity": constant_velocity_metrics(val, max_scenes=val_max_scenes)
    }
    steps = scene_steps(train_split)
    for row in wanted:
        model_cfg, train_cfg = build_configs(config, row=row, steps=steps, model={"hidden": hidden})
        train_cfg = replace(train_cfg, epochs=epochs, max_minutes=max_minutes, max_steps=max_steps,
                            batch_size=batch_size, num_workers=workers, val_every=10**6)  # fmt: skip
        run = out / f"row-{row}"
        console.print(f"[bold]Table 1 row {row}[/] ({PAPER_TABLE1[row][0]}) → {run}")
        init = first_stage(out / "row-1" / "last.pt", model_cfg) if two_stage else None
        reporter = make_reporter()
        try:
            train(cache_root=cache, split="train", val_split=None, run_dir=run,
                  model_config=model_cfg, train_config=train_cfg, overwrite=overwrite,
                  reporter=reporter, init=init)  # fmt: skip
        finally:
            reporter.stop()
        trained = open_trained(run / "last.pt", cache, "val", allow_other_version=False)
        results[f"row {row}"] = evaluate(trained.model, trained.data, max_scenes=val_max_scenes)
        (out / "ablation.json").write_text(json.dumps(results, indent=1))
    recipe = ", two-stage" if two_stage else ""
    table = Table(
        title=f"Table 1 on {cache} (val, {min(len(val), val_max_scenes or len(val))} scenes{recipe}) | paper (Argoverse 1 val)"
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


def first_stage(row1: Path, model_cfg: ModelConfig) -> InitPlan | None:
    """The init of a row with a temporal graph from row 1's VectorNet (FTGN_SPEC §3.4); None for
    row 1 itself (no temporal graph: the first stage)."""
    if not model_cfg.tg:
        return None
    plan = plan_init(load_checkpoint(row1), row1, build_model(model_cfg), DEFAULT_MODULES)
    console.print(plan.summary(), highlight=False, soft_wrap=True, markup=False)
    return plan
