"""``ftgn-prep synth``: realistic demo data in the exact Argoverse 1 (or 2) release layout."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Annotated

import typer
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeRemainingColumn

from ftgn.cli.exit_codes import cli_errors
from ftgn.cli.terminal import PlainLog, console, interactive
from ftgn.errors import ConfigError


def counts(values: dict[str, int]) -> str:
    return ", ".join(f"{k} {v:,}" for k, v in values.items())


@cli_errors
def synth(
    raw: Annotated[
        Path,
        typer.Argument(
            help="Folder to write the release into (AV1: map_files/, train/, val/, test_obs/; AV2: train/, val/, test/): new or empty, or holding this same synth (then nothing is written).",
        ),
    ],
    scenes: Annotated[int, typer.Option(min=1, help="Number of sequences over all splits.")] = 1000,
    seed: Annotated[
        int, typer.Option(min=0, help="Random seed; the same seed gives identical files.")
    ] = 0,
    overwrite: Annotated[
        bool, typer.Option("--overwrite", help="Replace the dataset RAW holds.")
    ] = False,
    format: Annotated[
        str,
        typer.Option(
            "--format",
            help="av1: forecasting CSVs + city vector maps; av2: scenario parquets + local map JSONs.",
        ),
    ] = "av1",
    profile: Annotated[
        str,
        typer.Option(
            help="Scene density: demo (about 15 agents and 72 lanes a scene, a few thousand lane "
            "segments a city) or dense (about 23 agents and 105 lanes, over 10,000 segments a city).",
        ),
    ] = "demo",
    workers: Annotated[
        int,
        typer.Option(
            min=0,
            help="Processes generating scenes; 0 = in this process (as everywhere in ftgn). The "
            "files are the same bytes for any number.",
        ),
    ] = 1,
) -> None:
    """Write synthetic Argoverse 1 forecasting CSVs and vector maps (or Argoverse 2 scenarios)."""
    from ftgn.pipeline.av1.synth import SYNTH_RECORD, SynthConfig, write_dataset

    if format not in ("av1", "av2"):
        raise ConfigError(f"--format {format!r}; expected one of ['av1', 'av2']", field="format")

    if format == "av2" and profile != "demo":
        raise ConfigError("--profile is for --format av1 (the AV2 generator has one density)",
                          field="profile")  # fmt: skip
    config = SynthConfig.of_profile(profile, scenes=scenes, seed=seed)
    log = None if interactive(console) else PlainLog(console, scenes, unit="scenes")
    done = 0

    def advance(n: int) -> None:
        nonlocal done
        done += n
        bar.advance(task, n)
        if log is not None:
            log.line(done)

    with Progress(
        "[progress.description]{task.description}", BarColumn(), MofNCompleteColumn(),
        TimeRemainingColumn(), console=console, transient=True, disable=log is not None,
    ) as bar:  # fmt: skip
        task = bar.add_task("synth", total=scenes)
        if format == "av2":
            av2_summary(raw, scenes, seed, advance, overwrite, workers)
            return
        summary = write_dataset(raw, config, progress=advance, overwrite=overwrite, workers=workers)
    if summary.unchanged:
        console.print(
            f"[green]unchanged[/] {raw} holds this synth already ({scenes:,} sequences, seed "
            f"{seed}; {SYNTH_RECORD}): nothing written",
            highlight=False,
        )
        return
    console.print(
        f"[green]wrote[/] {scenes:,} sequences to {raw} (seed {seed}, profile {profile})",
        highlight=False,
    )
    lanes = ", ".join(
        f"{c} {n:,} lanes ({summary.map_files[c].name})" for c, n in summary.lanes_per_city.items()
    )
    print_rows(
        ("splits", counts(summary.scenes_per_split)),
        ("cities", counts(summary.scenes_per_city)),
        ("maps", f"{lanes} in {raw / 'map_files'}"),
        ("rows", f"{summary.rows:,} CSV rows"),
    )


def print_rows(*rows: tuple[str, str]) -> None:
    """The summary's labelled lines, aligned."""
    for label, text in rows:
        console.print(f"  {label:<7}{text}", highlight=False, soft_wrap=True)


def av2_summary(
    raw: Path, scenes: int, seed: int, advance: Callable[[int], None], overwrite: bool,
    workers: int,
) -> None:  # fmt: skip
    """Write (or find) an Argoverse 2 synth and print what it holds."""
    from ftgn.pipeline.av2.synth import Av2SynthConfig, write_av2_dataset

    summary = write_av2_dataset(
        raw, Av2SynthConfig(scenes=scenes, seed=seed), progress=advance, overwrite=overwrite,
        workers=workers,
    )  # fmt: skip
    verb = "unchanged" if summary.unchanged else "wrote"
    console.print(
        f"[green]{verb}[/] {scenes:,} Argoverse 2 scenarios in {raw} (seed {seed})",
        highlight=False,
    )
    print_rows(
        ("splits", counts(summary.scenes_per_split)),
        ("cities", counts(summary.scenes_per_city)),
        ("maps", f"{summary.lanes:,} lane segments in {scenes:,} local maps"),
        ("rows", f"{summary.rows:,} parquet rows"),
    )
