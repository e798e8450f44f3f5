"""``ftgn train``: stream a cache and train FTGN; rich progress on a terminal, plain log lines
off one; it ends with the command that resumes the run."""

from __future__ import annotations

import shlex
from pathlib import Path
from typing import Annotated

import typer

from ftgn.cli.exit_codes import cli_errors
from ftgn.cli.ftgn import launch
from ftgn.cli.ftgn.config_files import build_configs, read_json, resume_configs, row_switches
from ftgn.cli.ftgn.recipe_options import (
    TC,
    BatchSize,
    ConfigFile,
    Epochs,
    Hidden,
    MaxMinutes,
    MaxSteps,
    ValMaxScenes,
    Workers,
)
from ftgn.cli.ftgn.trained import AllowOtherVersion, check_split, make_reporter, naming_checkpoint
from ftgn.cli.options import cache_to_read, existing_file
from ftgn.cli.terminal import console
from ftgn.errors import ConfigError
from ftgn.modeling.checkpoints import load_checkpoint
from ftgn.modeling.init_from import DEFAULT_MODULES, InitPlan, parse_modules, plan_init
from ftgn.modeling.model import TABLE1_ROWS, ModelConfig, build_model
from ftgn.modeling.steps import scene_steps
from ftgn.modeling.train import train as run_train
from ftgn.pipeline.cache.read.split_reader import CacheSplit, open_manifest


def resume_command(
    cache: str, out: Path, split: str, val_split: str | None, nproc: int
) -> str:  # fmt: skip
    """The command that continues this run: the checkpoint holds the recipe, so the cache, the
    splits and the run folder are all it needs."""
    args = ["ftgn", "train", "--cache", cache, "--out", str(out)]
    if split != "train":
        args += ["--split", split]
    if val_split != "val":
        args += ["--val-split", val_split or ""]
    if nproc > 1:
        args += ["--nproc", str(nproc)]
    return shlex.join([*args, "--resume", str(out / "last.pt")])


@cli_errors
def train(
    cache: Annotated[
        str,
        typer.Option(
            metavar="ROOT",
            help="Cache root or version folder: a path or a URL (file://, s3://, gs://).",
        ),
    ],
    out: Annotated[
        Path,
        typer.Option(
            help="Run folder (checkpoints, config, history); one that holds a run needs --resume or --overwrite."
        ),
    ],
    split: Annotated[str, typer.Option(help="Training split.")] = "train",
    val_split: Annotated[str, typer.Option(help="Validation split ('' for none).")] = "val",
    config: ConfigFile = None,
    row: Annotated[
        int | None,
        typer.Option(
            min=min(TABLE1_ROWS),
            max=max(TABLE1_ROWS),
            help="Preset of the paper's Table 1 row.",
            show_default="the full model, row 7",
        ),
    ] = None,
    epochs: Epochs = None,
    batch_size: BatchSize = None,
    lr: Annotated[
        float | None, typer.Option(min=0.0, help="Learning rate.", show_default=str(TC.lr))
    ] = None,
    hidden: Hidden = None,
    workers: Workers = None,
    max_minutes: MaxMinutes = None,
    max_steps: MaxSteps = None,
    val_every: Annotated[
        int | None,
        typer.Option(min=1, help="Validate every N epochs.", show_default=str(TC.val_every)),
    ] = None,
    checkpoint_every: Annotated[
        int | None,
        typer.Option(
            min=1,
            help="Also write last.pt every N steps.",
            show_default="at epoch ends and stops",
        ),
    ] = None,
    val_max_scenes: ValMaxScenes = None,
    threads: Annotated[
        int | None,
        typer.Option(min=1, help="torch intra-op threads.", show_default="torch's choice"),
    ] = None,
    precision: Annotated[
        str | None,
        typer.Option(
            help="fp32; bf16 (forward and backward on bf16 copies of the fp32 weights, "
            "optimizer and checkpoints fp32: for GPUs and CPUs with bf16 instructions; "
            "docs/training.md 'Precision'); fp64 (the same metrics on every CPU kind, slower: "
            "make demo).",
            show_default=TC.precision,
        ),
    ] = None,
    recompute_memory: Annotated[
        bool | None,
        typer.Option(
            "--recompute-memory/--hold-memory",
            help="Recompute the scene-memory encoder in backward instead of holding its "
            "activations: the same weights, less peak memory (a dense batch of 64: 1.7 "
            "instead of 3.1 GB), a slower step (18-21% there).",
            show_default="hold",
        ),
    ] = None,
    resume: Annotated[
        Path | None,
        typer.Option(help="Checkpoint to continue from (RUN/last.pt).", show_default="none"),
    ] = None,
    overwrite: Annotated[
        bool, typer.Option("--overwrite", help="Replace the run that --out holds.")
    ] = False,
    init_from: Annotated[
        Path | None,
        typer.Option(
            help="Checkpoint (ftgn train or import-official) to initialize --init-modules from; a new run only.",
            show_default="none",
        ),
    ] = None,
    init_modules: Annotated[
        str,
        typer.Option(help="With --init-from: comma-separated modules of the model to initialize."),
    ] = ",".join(DEFAULT_MODULES),
    allow_other_version: AllowOtherVersion = False,
    nproc: Annotated[
        int,
        typer.Option(min=1, help="DDP processes on this machine (re-runs itself under torchrun)."),
    ] = 1,
) -> None:
    """Train FTGN (or a Table 1 variant) on a cache split; the model's observed and future steps
    are the cache's unless the config file sets them."""
    version, manifest = open_manifest(cache_to_read(cache))
    check_split(manifest, split)
    if val_split:
        check_split(manifest, val_split, "val-split")
    if resume is not None:
        existing_file(resume, "checkpoint")
        if init_from is not None:
            raise ConfigError(
                "--init-from starts a new run; a resumed run keeps its checkpoint's weights "
                "(and its recorded init)",
                field="init-from",
            )
    if init_from is not None:
        existing_file(init_from, "checkpoint")
    train_options = {
        "epochs": epochs,
        "batch_size": batch_size,
        "lr": lr,
        "num_workers": workers,
        "max_minutes": max_minutes,
        "max_steps": max_steps,
        "val_every": val_every,
        "checkpoint_every": checkpoint_every,
        "val_max_scenes": val_max_scenes,
        "threads": threads,
        "precision": precision,
        "recompute_memory": recompute_memory,
    }
    steps = scene_steps(CacheSplit(version, manifest, split))
    model_cfg, train_cfg = build_configs(config, row=row, steps=steps, model={"hidden": hidden},
                                         train=train_options)  # fmt: skip
    if resume is not None:  # the run it was: its configs, with what may change where given
        data = read_json(config)
        model_given = {**(row_switches(row) if row is not None else {}),
                       **data.get("model", {}), "hidden": hidden}  # fmt: skip
        train_given = {**data.get("train", {}),
                       **{k: v for k, v in train_options.items() if v is not None}}  # fmt: skip
        with naming_checkpoint(resume):
            model_cfg, train_cfg = resume_configs(
                load_checkpoint(resume), path=resume, model=model_given, train=train_given
            )
    if nproc > 1 and not launch.under_torchrun():
        raise typer.Exit(launch.relaunch(nproc))
    init = None if init_from is None else planned_init(init_from, init_modules, model_cfg)
    reporter = make_reporter()
    try:
        with naming_checkpoint(resume):
            result = run_train(
                cache_root=cache,
                split=split,
                val_split=val_split or None,
                run_dir=out,
                model_config=model_cfg,
                train_config=train_cfg,
                resume=resume,
                allow_other_version=allow_other_version,
                overwrite=overwrite,
                reporter=reporter,
                init=init,
            )
    finally:
        reporter.stop()
    if launch.launched_rank() != 0:
        return
    nproc = launch.local_ranks(nproc)
    where = f"at epoch {result.epoch}, step {result.step}; checkpoint {out / 'last.pt'}"
    if result.finished:
        console.print(f"[green]finished[/] {where}", highlight=False, soft_wrap=True)
        return
    console.print(f"[yellow]stopped[/] {where}; resume with:", highlight=False, soft_wrap=True)
    console.print(
        f"  {resume_command(cache, out, split, val_split or None, nproc)}",
        highlight=False,
        soft_wrap=True,
        markup=False,
    )


def planned_init(path: Path, modules: str, model_cfg: ModelConfig) -> InitPlan:
    """The checked init of ``--init-from``, its one-line summary printed (rank 0)."""
    wanted = parse_modules(modules)
    with naming_checkpoint(path):
        plan = plan_init(load_checkpoint(path), path, build_model(model_cfg), wanted)
    if launch.launched_rank() == 0:
        console.print(plan.summary() + "; per tensor in RUN/init_report.json",
                      highlight=False, soft_wrap=True, markup=False)  # fmt: skip
    return plan
