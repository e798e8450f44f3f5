"""``ftgn-prep build-cache``: raw Argoverse files → a verified, versioned shard cache."""

from __future__ import annotations

import dataclasses
import json
import os
import time
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)
from rich.table import Table

from ftgn.cli.common import cli_errors, console
from ftgn.errors import ConfigError
from ftgn.pipeline.cache.build import build_cache as run_build
from ftgn.pipeline.cache.engines import get_runner
from ftgn.pipeline.cache.plan import BuildPlan
from ftgn.pipeline.cache.stats import bytes_per_scene, split_bytes
from ftgn.pipeline.cache.store import local_path
from ftgn.pipeline.cache.worker import ShardResult
from ftgn.pipeline.config import CacheConfig, from_dict, to_dict
from ftgn.pipeline.formats import detect_format, get_format


def load_config(
    path: Path | None, scenes_per_shard: int | None, variants: int | None,
    input_format: str | None = None, raw: Path | None = None,
) -> CacheConfig:  # fmt: skip
    """The config file (JSON of a CacheConfig) with command-line overrides on top.

    ``input_format`` (av1, av2; None or auto: the file's ``format``, else detected from ``raw``,
    else av1) picks the scene defaults: AV2 horizons for av2 unless the file sets them.
    """
    data: dict[str, Any] = {}
    if path is not None:
        try:
            data = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise ConfigError(f"cannot read config ({exc})", path=path) from None
        if not isinstance(data, dict) or not isinstance(data.get("scene", {}), dict):
            raise ConfigError("expected a JSON object of CacheConfig fields", path=path)
    if input_format not in (None, "auto"):
        data["format"] = input_format
    elif "format" not in data:
        data["format"] = detect_format(raw) if raw is not None else "av1"
    defaults = to_dict(get_format(data["format"]).default_scene_config())
    data["scene"] = {**defaults, **data.get("scene", {})}
    config = from_dict(CacheConfig, data)
    if variants is not None:
        config = dataclasses.replace(
            config, augment=dataclasses.replace(config.augment, variants=variants)
        )
    if scenes_per_shard is not None:
        config = dataclasses.replace(config, scenes_per_shard=scenes_per_shard)
    return config


@cli_errors
def build_cache(
    raw: Annotated[
        Path,
        typer.Argument(
            help="Raw data root: AV1 train/, val/, test_obs/ with data/*.csv; AV2 train/, val/, test/ with <scenario_id>/ folders."
        ),
    ],
    out: Annotated[
        str, typer.Option(help="Cache root (path or file:// URL); versions live in ROOT/v-<id>.")
    ],
    maps: Annotated[
        Path | None, typer.Option(help="Folder of city vector-map XML files (AV1 only).")
    ] = None,
    input_format: Annotated[
        str,
        typer.Option(
            "--format", help="av1, av2, or auto (the config file's, else detected from RAW)."
        ),
    ] = "auto",
    split: Annotated[
        list[str] | None, typer.Option(help="Split(s) to build (default: all found).")
    ] = None,
    workers: Annotated[
        int, typer.Option(help="Worker processes (default: CPU count; ray: one per cluster CPU).")
    ] = 0,
    scenes_per_shard: Annotated[int | None, typer.Option(help="Scenes per shard.")] = None,
    augment_variants: Annotated[
        int | None, typer.Option(help="Cached augmentation variants per scene.")
    ] = None,
    config: Annotated[Path | None, typer.Option(help="JSON file of a CacheConfig.")] = None,
    no_new_version: Annotated[
        bool,
        typer.Option(
            "--no-new-version", help="Refuse to build when ROOT holds a different version."
        ),
    ] = False,
    engine: Annotated[str, typer.Option(help="local (process pool) or ray.")] = "local",
    address: Annotated[
        str | None,
        typer.Option(
            help="Ray cluster to use (auto, HOST:6379, ray://HOST:10001); default: start Ray locally."
        ),
    ] = None,
) -> None:
    """Build (or resume) the cache version defined by the inputs and config.

    bytes/scene: every byte of a split's shard folders on disk (array chunks, Zarr metadata and each shard's shard.json sidecar) divided by its scenes.
    """
    cfg = load_config(config, scenes_per_shard, augment_variants, input_format, raw)
    n_workers = workers or os.cpu_count() or 1
    runner = get_runner(engine, address=address, actors=workers)
    out_root = local_path(out)
    progress = Progress(
        TextColumn("[progress.description]{task.description}"), BarColumn(), MofNCompleteColumn(),
        TextColumn("{task.fields[rate]}"), TimeElapsedColumn(), TimeRemainingColumn(),
        console=console,
    )  # fmt: skip
    state: dict[str, Any] = {}

    def on_plan(plan: BuildPlan, previous: list[str]) -> None:
        console.print(f"version [bold]{plan.version_root.name}[/] → {plan.version_root}")
        if previous:
            console.print(
                "[yellow]a different version exists under this root; building a new one:[/]"
            )
            for why in previous:
                console.print(f"  - {why}")
        total = sum(len(t.files) for t in plan.tasks)
        state["task"] = progress.add_task("scenes", total=total, rate="")
        state["t0"] = None
        state["built"] = 0
        progress.start()

    def on_shard(result: ShardResult) -> None:
        files = result.num_scenes + len(result.quarantine)
        if not result.reused:
            state["t0"] = state["t0"] or time.perf_counter() - result.seconds
            state["built"] += files
            dt = max(time.perf_counter() - state["t0"], 1e-9)
            progress.update(state["task"], rate=f"{state['built'] / dt:,.0f} scenes/s")
        progress.advance(state["task"], files)

    try:
        report = run_build(
            raw, maps, out_root, splits=split, workers=n_workers, config=cfg,
            refuse_new_version=no_new_version, on_plan=on_plan, on_shard=on_shard, runner=runner,
        )  # fmt: skip
    finally:
        progress.stop()
    table = Table(title=f"cache {report.version_root.name}")
    for col in ("split", "scenes", "shards", "reused", "quarantined", "MB", "bytes/scene"):
        table.add_column(col, justify="right")
    for s in sorted({r.split for r in report.results}):
        rs = [r for r in report.results if r.split == s]
        scenes = sum(r.num_scenes for r in rs)
        size = split_bytes(report.version_root, [r.path for r in rs])
        per = bytes_per_scene(size, scenes)
        table.add_row(
            s, str(scenes), str(len(rs)), str(sum(r.reused for r in rs)),
            str(sum(len(r.quarantine) for r in rs)), f"{size / 1e6:.1f}",
            f"{per:,.0f}" if per else "-",
        )  # fmt: skip
    console.print(table)
    if report.quarantined:
        console.print(
            f"[yellow]{len(report.quarantined)} file(s) quarantined[/] (see quarantine.jsonl):"
        )
        for q in report.quarantined[:10]:
            console.print(f"  {q['reason']}", highlight=False)
    state_word = "up to date" if report.up_to_date else "built"
    console.print(
        f"[green]{state_word}[/] {report.scenes} scenes in {report.seconds:.1f} s → {report.version_root}"
    )
