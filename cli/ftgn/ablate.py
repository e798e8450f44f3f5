"""``ftgn ablate``: train and score the rows of the paper's Table 1 on one cache."""

from __future__ import annotations

import json
import shlex
import sys
from datetime import UTC, datetime
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.table import Table

from ftgn.cli.exit_codes import cli_errors
from ftgn.cli.ftgn.config_files import build_configs, replace
from ftgn.cli.ftgn.recipe_options import (
    BatchSize,
    ConfigFile,
    Epochs,
    Hidden,
    MaxMinutes,
    MaxSteps,
    ValMaxScenes,
    Workers,
)
from ftgn.cli.ftgn.trained import SHOWN, make_reporter, open_split, open_trained
from ftgn.cli.terminal import console
from ftgn.errors import ConfigError
from ftgn.modeling.ablation import (
    RowSpec,
    load_scores,
    parse_rows,
    run_folder,
    run_state,
    save_scores,
    scores_key,
    seeded,
)
from ftgn.modeling.checkpoints import load_checkpoint
from ftgn.modeling.evaluate import constant_velocity_metrics, scene_count, scene_scores
from ftgn.modeling.init_from import DEFAULT_MODULES, InitPlan, plan_init
from ftgn.modeling.intervals import RESAMPLES, compare_models
from ftgn.modeling.kernel_settings import machine_record
from ftgn.modeling.metrics import F64
from ftgn.modeling.model import ModelConfig, build_model
from ftgn.modeling.steps import scene_steps
from ftgn.modeling.train import Interrupted, train

PAPER_TABLE1 = {
    1: ("—", 0.81, 1.32, 0.15, 1.94), 2: ("TG", 0.75, 1.18, 0.12, 1.81),
    3: ("TG+Seq", 0.76, 1.19, 0.13, 1.82), 4: ("TG+Scene", 0.75, 1.15, 0.12, 1.78),
    5: ("TG+Seq+Scene", 0.74, 1.14, 0.12, 1.77), 6: ("+Goal Pred.", 0.74, 1.12, 0.12, 1.73),
    7: ("+Goal Loss (full)", 0.73, 1.08, 0.10, 1.68),
}  # fmt: skip
"""Table 1 of the paper (Argoverse 1 validation, K = 6): row → (components, minADE, minFDE,
MR, brier-minFDE), the columns of :data:`~ftgn.cli.ftgn.trained.SHOWN`."""


@cli_errors
def ablate(
    cache: Annotated[
        str, typer.Option(metavar="ROOT", help="Cache root or version folder: a path or a URL.")
    ],
    out: Annotated[Path, typer.Option(help="Folder for one run per row and ablation.json.")],
    rows: Annotated[
        str,
        typer.Option(
            help="Comma-separated Table 1 rows; ROW-residual is the row with the residual "
            "temporal loop (tg_residual), e.g. 1,7,7-residual."
        ),
    ] = "1,2,3,4,5,6,7",
    seeds: Annotated[
        int,
        typer.Option(
            min=1,
            help="Training seeds per row (the config's seed, +1, ...): each row's mean ± sd "
            "over seeds and a paired bootstrap 95% interval of its difference from --reference.",
        ),
    ] = 1,
    reference: Annotated[
        str | None,
        typer.Option(
            metavar="ROW",
            help="The row the others are compared with.",
            show_default="the first row",
        ),
    ] = None,
    config: ConfigFile = None,
    epochs: Epochs = None,
    max_minutes: MaxMinutes = None,
    max_steps: MaxSteps = None,
    batch_size: BatchSize = None,
    hidden: Hidden = None,
    workers: Workers = None,
    val_max_scenes: ValMaxScenes = None,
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
    val_cache: Annotated[
        str | None,
        typer.Option(
            metavar="ROOT",
            help="Score on this cache's val split instead (e.g. a dense-profile one): the runs "
            "train on --cache as always, and are reused.",
            show_default="--cache",
        ),
    ] = None,
    results_file: Annotated[
        Path | None,
        typer.Option(
            "--results",
            metavar="FILE",
            help="Also write the results JSON to FILE.",
            show_default="none",
        ),
    ] = None,
) -> None:
    """Train each Table 1 row with the same recipe and seeds, score it on val, print the table.

    Rerun the same command to go on where it stopped: finished runs are kept, an interrupted
    one resumes from its last.pt."""
    wanted = parse_rows(rows)
    ref = wanted[0] if reference is None else _reference(reference, wanted)
    if two_stage:  # row 1 is the first stage: trained first, and scored with the others
        wanted = [RowSpec(1), *(r for r in wanted if r != RowSpec(1))]
    if out.exists() and not out.is_dir():
        raise ConfigError("is a file; expected a folder for the runs", path=out)
    scored_on = val_cache or cache
    val = open_split(scored_on, "val")
    train_split = open_split(cache, "train")
    steps = scene_steps(train_split)
    per_scene: dict[str, list[dict[str, F64]]] = {}
    scene_ids: list[str] | None = None
    for spec in wanted:
        model_cfg, base_cfg = build_configs(config, row=spec.row, steps=steps,
                                            model={"hidden": hidden, **spec.model_overrides()})  # fmt: skip
        base_cfg = replace(base_cfg, epochs=epochs, max_minutes=max_minutes, max_steps=max_steps,
                           batch_size=batch_size, num_workers=workers, val_every=10**6)  # fmt: skip
        # a long comparison is interrupted and rerun: lose at most this many steps of a run
        base_cfg = replace(base_cfg, checkpoint_every=base_cfg.checkpoint_every or 100)
        for k in range(seeds):
            train_cfg = seeded(base_cfg, k)
            run = run_folder(out, spec, k, seeds)
            label = f"seed {train_cfg.seed}" + (f" ({k + 1} of {seeds})" if seeds > 1 else "")
            state = "new" if overwrite else run_state(run, model_cfg, train_cfg)
            console.print(f"[bold]Table 1 row {spec.name}[/] ({PAPER_TABLE1[spec.row][0]}), "
                          f"{label} → {run}" + (" (done)" if state == "done" else ""))  # fmt: skip
            if state != "done":
                init = None
                if two_stage and state == "new":
                    init = first_stage(run_folder(out, RowSpec(1), k, seeds) / "last.pt", model_cfg)
                reporter = make_reporter()
                try:
                    _train(cache_root=cache, split="train", val_split=None, run_dir=run,
                          model_config=model_cfg, train_config=train_cfg,
                          overwrite=overwrite or state == "new", reporter=reporter, init=init,
                          resume=run / "last.pt" if state == "resume" else None)  # fmt: skip
                finally:
                    reporter.stop()
            ids, metrics = _scores(run, scored_on, val_max_scenes, other=val_cache is not None)
            if scene_ids is not None and ids != scene_ids:
                raise ConfigError("scored other scenes than the rows before it", path=run)
            scene_ids = ids
            per_scene.setdefault(spec.name, []).append(metrics)
    n = scene_count(val, val_max_scenes)
    baseline = constant_velocity_metrics(val, max_scenes=val_max_scenes)  # the cache's rules
    results = {
        "command": shlex.join(["ftgn", *sys.argv[1:]]) if sys.argv[0].endswith("ftgn") else
        "ftgn ablate", "date": datetime.now(UTC).isoformat(timespec="seconds"),
        "machine": machine_record(), "cache": str(cache), "val_cache": str(scored_on),
        "train_dataset_version": train_split.version_id, "dataset_version": val.version_id,
        "split": "val", "scenes": n, "seeds": seeds, "reference": ref.name,
        "two_stage": two_stage, "resamples": RESAMPLES, "level": 0.95,
        "model": {spec.name: _model_record(out, spec, seeds) for spec in wanted},
        "rows": compare_models(per_scene, ref.name, SHOWN),
        "constant velocity": {k: baseline[k] for k in SHOWN if k in baseline},
    }  # fmt: skip
    name = "ablation.json" if val_cache is None else f"ablation-{val.version_id[:16]}.json"
    text = json.dumps(results, indent=1) + "\n"
    (out / name).write_text(text)
    if results_file is not None:
        results_file.parent.mkdir(parents=True, exist_ok=True)
        results_file.write_text(text)
    recipe = ", two-stage" if two_stage else ""
    title = f"Table 1 on {scored_on} (val, {n} scenes, {seeds} seed{'s' * (seeds > 1)}{recipe})"
    console.print(metrics_by_row(title, results, wanted))
    console.print(differences_by_row(results, wanted, ref))
    console.print(f"saved to {out / name}" + (f" and {results_file}" if results_file else ""))


def _train(**kwargs: Any) -> None:
    """:func:`train`, with a Ctrl-C's advice for ablate: rerun the command (not --resume)."""
    try:
        train(**kwargs)
    except Interrupted as exc:
        saved = exc.reason.split("; continue with", 1)[0]
        raise Interrupted(
            f"{saved}; rerun the same ftgn ablate command to go on: finished "
            "runs are kept, this one resumes"
        ) from None


def _reference(name: str, wanted: list[RowSpec]) -> RowSpec:
    try:
        specs = parse_rows(name)
    except ConfigError as exc:
        raise ConfigError(exc.reason, field="reference") from None
    if len(specs) != 1 or specs[0] not in wanted:
        raise ConfigError(f"{name!r}; expected one of --rows", field="reference")
    return specs[0]


def _scores(run: Path, cache: str, max_scenes: int | None, *, other: bool
            ) -> tuple[list[str], dict[str, F64]]:  # fmt: skip
    """The per-scene scores of ``run``'s last.pt on ``cache``'s val split (``other``: a cache
    the run did not train on), saved in the run folder after the first time."""
    ckpt = load_checkpoint(run / "last.pt")
    version = open_split(cache, "val").version_id
    key = scores_key(str(ckpt["params_hash"]), f"{version[:16]}/val", max_scenes)
    saved = load_scores(run, key)
    if saved is not None:
        return saved
    trained = open_trained(run / "last.pt", cache, "val", allow_other_version=other)
    ids, metrics = scene_scores(trained.model, trained.data, max_scenes=max_scenes)
    save_scores(run, key, ids, metrics)
    return ids, metrics


def _model_record(out: Path, spec: RowSpec, seeds: int) -> dict[str, object]:
    """The recipe of a row's runs (their shared model and train configs, seeds apart)."""
    ckpt = load_checkpoint(run_folder(out, spec, 0, seeds) / "last.pt")
    return {"model_config": ckpt["model_config"], "train_config": ckpt["train_config"],
            "steps": int(ckpt["step"])}  # fmt: skip


def metrics_by_row(title: str, results: dict[str, Any], wanted: list[RowSpec]) -> Table:
    """Each row's mean ± sd over seeds of each shown metric, with the paper's numbers."""
    table = Table(title=title)
    for name in ("row", "components"):
        table.add_column(name)
    for k in SHOWN:
        table.add_column(f"{k}₆", justify="right")
    table.add_column("paper minFDE₆ / MR₆", justify="right", style="dim")
    cv = results["constant velocity"]
    table.add_row("CV", "constant velocity", *(f"{cv[k]:.3f}" if k in cv else "—" for k in SHOWN),
                  "")  # fmt: skip
    for spec in wanted:
        metrics = results["rows"][spec.name]["metrics"]
        cells = [_mean_sd(metrics[k]) for k in SHOWN]
        components, _, fde, mr, _ = PAPER_TABLE1[spec.row]
        extra = " + residual loop" if spec.residual else ""
        table.add_row(spec.name, f"{components}{extra}", *cells, f"{fde:.2f} / {mr:.2f}")
    return table


def differences_by_row(results: dict[str, Any], wanted: list[RowSpec], ref: RowSpec) -> Table:
    """Each row's difference from ``ref`` and its 95% interval (negative: better)."""
    table = Table(title=f"difference from row {ref.name}, paired bootstrap 95% interval over "
                        "scenes and seeds (negative: better)")  # fmt: skip
    table.add_column("row")
    for k in SHOWN:
        table.add_column(f"Δ {k}₆", justify="right")
    for spec in wanted:
        if spec == ref:
            continue
        diff = results["rows"][spec.name]["vs_reference"]
        table.add_row(spec.name, *(_interval(diff[k]) for k in SHOWN))
    return table


def _mean_sd(s: dict[str, float]) -> str:
    return f"{s['mean']:.3f} ± {s['sd']:.3f}" if s["seeds"] > 1 else f"{s['mean']:.3f}"


def _interval(d: dict[str, float]) -> str:
    mark = "*" if d["low"] > 0 or d["high"] < 0 else " "
    return f"{d['difference']:+.3f} [{d['low']:+.3f}, {d['high']:+.3f}]{mark}"


def first_stage(row1: Path, model_cfg: ModelConfig) -> InitPlan | None:
    """The init of a row with a temporal graph from row 1's VectorNet (FTGN_SPEC §3.4); None for
    row 1 itself (no temporal graph: the first stage)."""
    if not model_cfg.tg:
        return None
    plan = plan_init(load_checkpoint(row1), row1, build_model(model_cfg), DEFAULT_MODULES)
    console.print(plan.summary(), highlight=False, soft_wrap=True, markup=False)
    return plan
