"""``ftgn eval``: Argoverse metrics of a checkpoint on a cache split, next to constant velocity;
with ``--report DIR`` also the metrics by slice, the failures and a page to open in a browser."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Any

import numpy as np
import typer
from rich.table import Table

from ftgn.cli.exit_codes import cli_errors
from ftgn.cli.ftgn.trained import (
    SHOWN_AV2,
    AllowOtherVersion,
    Trained,
    metrics_table,
    open_trained,
)
from ftgn.cli.terminal import console
from ftgn.errors import ConfigError
from ftgn.modeling.evaluate import (
    EVAL_BATCH_SIZE,
    constant_velocity_metrics,
    evaluate,
    metric_set_of,
    scene_scores,
)
from ftgn.modeling.report.collect import scene_set, score_model
from ftgn.modeling.report.contents import BASELINE, SHOWN, report_data
from ftgn.modeling.report.slices import row
from ftgn.modeling.report.write import check_report_dir, write_report


def model_names(checkpoint: Path, compare: Path | None) -> tuple[str, str]:
    """Names of the two models in a report: their checkpoints' folder and file (distinct)."""
    a = f"{checkpoint.parent.name}/{checkpoint.name}"
    b = "" if compare is None else f"{compare.parent.name}/{compare.name}"
    return (a, b) if a != b else (f"{a} (A)", f"{b} (B)")


def report(
    out: Path, runs: list[tuple[str, Path, Trained]], *, split: str, batch_size: int,
    max_scenes: int | None, worst: int, overwrite: bool = False, explore: int = 0,
) -> dict[str, Any]:  # fmt: skip
    """Write the report folder (with ``explore``: an explorer page for each of that many worst
    scenes); returns its overall row (the models' means ``ftgn eval`` prints and, with two,
    their difference)."""
    data_split = runs[0][2].data
    scenes = scene_set(data_split, max_scenes)
    models = [
        score_model(name, run.model, data_split, batch_size=batch_size, max_scenes=max_scenes,
                    keep=max(worst, explore) if i == 0 else 0)
        for i, (name, _, run) in enumerate(runs)
    ]  # fmt: skip
    data = report_data(scenes, models, split=split, worst_k=worst, explore_k=explore,
                       sources={name: str(path) for name, path, _ in runs})  # fmt: skip
    page = write_report(out, data, models[0], data_split, overwrite=overwrite,
                        step_frames=runs[0][2].model.config.time_split_size)  # fmt: skip
    console.print(f"[green]wrote[/] {page} and {out / 'report.json'}")
    overall: dict[str, Any] = data["overall"]
    return overall


def compared(runs: list[tuple[str, Path, Trained]], *, batch_size: int,
             max_scenes: int | None) -> dict[str, Any]:  # fmt: skip
    """Both models on the same scenes, as the report's overall row: each one's means (what
    ``ftgn eval`` prints for it alone, bit for bit), the difference and its paired bootstrap
    interval."""
    (name_a, _, a), (name_b, _, b) = runs
    ids_a, per_a = scene_scores(a.model, a.data, max_scenes=max_scenes, batch_size=batch_size)
    ids_b, per_b = scene_scores(b.model, b.data, max_scenes=max_scenes, batch_size=batch_size)
    if ids_a != ids_b:  # the same cache and limit give the same scenes; a guard all the same
        raise ConfigError("the two checkpoints were scored on other scenes", field="compare")
    every = np.ones(len(ids_a), bool)
    return row("all scenes", every, {name_a: per_a, name_b: per_b}, (name_a, name_b), SHOWN)


def interval_table(overall: dict[str, Any], name_a: str, name_b: str) -> Table:
    """B - A of each shown metric with its paired bootstrap 95% interval."""
    table = Table(title=f"B − A: {name_b} minus {name_a}, paired bootstrap 95% interval over "
                        f"{overall['scenes']} scenes (negative: B is better)")  # fmt: skip
    table.add_column("metric")
    for col in ("B − A", "95% interval", "sure?"):
        table.add_column(col, justify="right")
    for k in SHOWN:
        ci = overall["difference_interval"].get(k)
        if ci is None:
            continue
        sure = "yes" if ci["low"] > 0 or ci["high"] < 0 else "no (holds 0)"
        table.add_row(f"{k}₆", f"{ci['difference']:+.3f}",
                      f"[{ci['low']:+.3f}, {ci['high']:+.3f}]", sure)  # fmt: skip
    return table


@cli_errors
def eval_command(
    checkpoint: Annotated[Path, typer.Option(help="Checkpoint (.pt) written by ftgn train.")],
    cache: Annotated[
        str, typer.Option(metavar="ROOT", help="Cache root or version folder: a path or a URL.")
    ],
    split: Annotated[str, typer.Option(help="Split with ground truth.")] = "val",
    batch_size: Annotated[int, typer.Option(min=1, help="Scenes per batch.")] = EVAL_BATCH_SIZE,
    max_scenes: Annotated[
        int | None,
        typer.Option(min=1, help="Exactly the first N scenes of the split.", show_default="all"),
    ] = None,
    baseline: Annotated[bool, typer.Option(help="Also score constant velocity.")] = True,
    json_out: Annotated[
        bool, typer.Option("--json", help="Print JSON instead of a table.")
    ] = False,
    report_dir: Annotated[
        Path | None,
        typer.Option(
            "--report",
            metavar="DIR",
            show_default="none",
            help="Also write DIR/index.html and DIR/report.json: metrics by slice, failure kinds, the worst scenes drawn.",
        ),
    ] = None,
    compare: Annotated[
        Path | None,
        typer.Option(
            metavar="CKPT2",
            show_default="none",
            help="A second checkpoint scored on the same scenes, beside the first (with --report: per slice, with the difference).",
        ),
    ] = None,
    worst: Annotated[
        int,
        typer.Option(min=0, metavar="K", help="With --report: draw the K worst scenes by minFDE₆."),
    ] = 24,
    explore: Annotated[
        int,
        typer.Option(
            min=0,
            metavar="K",
            help="With --report: also write DIR/explore/*.html, each of the K worst scenes as a page to play in a browser (linked from the gallery).",
        ),
    ] = 0,
    allow_other_version: AllowOtherVersion = False,
    overwrite: Annotated[
        bool, typer.Option("--overwrite", help="With --report: replace the report DIR holds.")
    ] = False,
) -> None:
    """Score a checkpoint with minADE/minFDE/MR/brier-minFDE (K = 6, 2 m; AV2 caches: AV2's rules, K = 1 too)."""
    if report_dir is not None:
        check_report_dir(report_dir, overwrite=overwrite)
    elif explore:
        raise ConfigError("needs --report DIR: the pages go into the report", field="explore")
    run = open_trained(checkpoint, cache, split, allow_other_version=allow_other_version)
    av2 = metric_set_of(run.data) == "av2"
    name_a, name_b = model_names(checkpoint, compare)
    runs = [(name_a, checkpoint, run)]
    if compare is not None:
        other = open_trained(compare, cache, split, allow_other_version=allow_other_version)
        runs.append((name_b, compare, other))
    overall: dict[str, Any] | None = None
    rows: dict[str, dict[str, float]]
    if report_dir is not None:
        overall = report(report_dir, runs, split=split, batch_size=batch_size,
                         max_scenes=max_scenes, worst=worst, overwrite=overwrite,
                         explore=explore)  # fmt: skip
        rows = dict(overall["models"])
        if not baseline:
            rows.pop(BASELINE)
    else:
        if compare is not None:
            overall = compared(runs, batch_size=batch_size, max_scenes=max_scenes)
            rows = dict(overall["models"])
        else:
            rows = {name_a: evaluate(run.model, run.data, batch_size=batch_size,
                                     max_scenes=max_scenes)}  # fmt: skip
        if baseline:
            rows[BASELINE] = constant_velocity_metrics(run.data, max_scenes=max_scenes)
    if compare is None:  # one model: the row keeps the name eval has always printed
        rows = {"FTGN" if k == name_a else k: v for k, v in rows.items()}
    if json_out:
        typer.echo(json.dumps(rows, indent=1))
    else:
        scenes = min(len(run.data), max_scenes or len(run.data))
        rules = " (Argoverse 2 rules: 6 s, K = 6 and 1, miss > 2 m)" if av2 else ""
        title = f"{split}: {scenes} scenes{rules}"
        console.print(metrics_table(title, rows, SHOWN_AV2 if av2 else SHOWN))
        if overall is not None and compare is not None:
            console.print(interval_table(overall, name_a, name_b))
