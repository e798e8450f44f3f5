"""``ftgn eval``: Argoverse metrics of a checkpoint on a cache split, next to constant velocity;
with ``--report DIR`` also the metrics by slice, the failures and a page to open in a browser."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer

from ftgn.cli.common import cli_errors, console
from ftgn.cli.ftgn.shared import (
    SHOWN,
    SHOWN_AV2,
    AllowOtherVersion,
    Trained,
    metrics_table,
    open_trained,
)
from ftgn.modeling.evaluate import constant_velocity_metrics, evaluate, metric_set_of
from ftgn.modeling.report.build import BASELINE, report_data
from ftgn.modeling.report.collect import scene_set, score_model
from ftgn.modeling.report.write import check_report_dir, write_report


def model_names(checkpoint: Path, compare: Path | None) -> tuple[str, str]:
    """Names of the two models in a report: their checkpoints' folder and file (distinct)."""
    a = f"{checkpoint.parent.name}/{checkpoint.name}"
    b = "" if compare is None else f"{compare.parent.name}/{compare.name}"
    return (a, b) if a != b else (f"{a} (A)", f"{b} (B)")


def report(
    out: Path, runs: list[tuple[str, Path, Trained]], *, split: str, batch_size: int,
    max_scenes: int | None, worst: int,
) -> dict[str, dict[str, float]]:  # fmt: skip
    """Write the report folder; returns the overall rows (the ones ``ftgn eval`` prints)."""
    data_split = runs[0][2].data
    scenes = scene_set(data_split, max_scenes)
    models = [
        score_model(name, run.model, data_split, batch_size=batch_size, max_scenes=max_scenes,
                    keep=worst if i == 0 else 0)
        for i, (name, _, run) in enumerate(runs)
    ]  # fmt: skip
    data = report_data(scenes, models, split=split, worst_k=worst,
                       sources={name: str(path) for name, path, _ in runs})  # fmt: skip
    page = write_report(out, data, models[0], data_split)
    console.print(f"[green]wrote[/] {page} and {out / 'report.json'}")
    overall: dict[str, dict[str, float]] = data["overall"]["models"]
    return overall


@cli_errors
def eval_command(
    checkpoint: Annotated[Path, typer.Option(help="Checkpoint (.pt) written by ftgn train.")],
    cache: Annotated[
        str, typer.Option(metavar="ROOT", help="Cache root or version folder: a path or a URL.")
    ],
    split: Annotated[str, typer.Option(help="Split with ground truth.")] = "val",
    batch_size: Annotated[int, typer.Option(min=1, help="Scenes per batch.")] = 64,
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
    allow_other_version: AllowOtherVersion = False,
) -> None:
    """Score a checkpoint with minADE/minFDE/MR/brier-minFDE (K = 6, 2 m; AV2 caches: AV2's rules, K = 1 too)."""
    if report_dir is not None:
        check_report_dir(report_dir)
    run = open_trained(checkpoint, cache, split, allow_other_version=allow_other_version)
    av2 = metric_set_of(run.data) == "av2"
    name_a, name_b = model_names(checkpoint, compare)
    runs = [(name_a, checkpoint, run)]
    if compare is not None:
        other = open_trained(compare, cache, split, allow_other_version=allow_other_version)
        runs.append((name_b, compare, other))
    if report_dir is not None:
        rows = report(report_dir, runs, split=split, batch_size=batch_size,
                      max_scenes=max_scenes, worst=worst)  # fmt: skip
        if not baseline:
            rows.pop(BASELINE)
    else:
        rows = {name: evaluate(r.model, r.data, batch_size=batch_size, max_scenes=max_scenes)
                for name, _, r in runs}  # fmt: skip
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
