"""``ftgn-prep build-cache``: raw Argoverse files → a verified, versioned shard cache."""

from __future__ import annotations

import dataclasses
import json
import os
import time
from functools import partial
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TaskID,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)
from rich.table import Table

from ftgn.cli.exit_codes import cli_errors
from ftgn.cli.options import cache_option, cache_to_build, existing_file, existing_folder
from ftgn.cli.terminal import PlainLog, console, interactive
from ftgn.errors import ConfigError
from ftgn.pipeline.cache.builder.driver import build_cache as run_build
from ftgn.pipeline.cache.builder.engines import Runner, get_runner, run_local
from ftgn.pipeline.cache.builder.planning import BuildPlan
from ftgn.pipeline.cache.builder.shard_worker import ShardResult
from ftgn.pipeline.cache.summary.stats import bytes_per_scene, split_bytes
from ftgn.pipeline.config import CacheConfig, from_dict, to_dict
from ftgn.pipeline.format_registry import detect_format, get_format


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
        if raw is not None:
            hint = misplaced_input_hint(Path(raw))
            if hint is not None:
                raise ConfigError(hint, path=raw)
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


DEFAULTS = CacheConfig()


class BuildProgress:
    """build-cache's progress: a rich bar on a terminal; plain lines (scenes done, scenes/s,
    ETA) at a fixed interval anywhere else."""

    def __init__(self) -> None:
        self.rich = interactive(console)
        self.bar = Progress(
            TextColumn("[progress.description]{task.description}"), BarColumn(),
            MofNCompleteColumn(), TextColumn("{task.fields[rate]}"), TimeElapsedColumn(),
            TimeRemainingColumn(), console=console,
        )  # fmt: skip
        self.log: PlainLog | None = None
        self.task: TaskID | None = None
        self.t0: float | None = None
        self.built = 0
        self.done = 0
        self.rate = ""

    def start(self, total: int) -> None:
        if self.rich:
            self.task = self.bar.add_task("scenes", total=total, rate="")
            self.bar.start()
        else:
            self.log = PlainLog(console, total, unit="scenes")

    def on_shard(self, result: ShardResult) -> None:
        files = result.num_scenes + len(result.quarantine)
        if not result.reused:
            self.t0 = self.t0 or time.perf_counter() - result.seconds
            self.built += files
            dt = max(time.perf_counter() - self.t0, 1e-9)
            self.rate = f"{self.built / dt:,.0f} scenes/s"
        self.done += files
        if result.reused and self.log is not None:
            self.log.skip(files)
        if self.task is not None:
            self.bar.update(self.task, rate=self.rate)
            self.bar.advance(self.task, files)
        elif self.log is not None:
            self.log.line(self.done, self.rate or "reused")

    def stop(self) -> None:
        self.bar.stop()


def workers_and_runner(engine: str, workers: int | None, address: str | None) -> tuple[int, Runner]:
    """``--workers`` has one meaning: N >= 0 processes, 0 = in the calling process (default one
    per CPU). Ray has no calling-process mode: at least one actor (default one per cluster
    CPU)."""
    cpus = os.cpu_count() or 1
    if engine == "ray":
        actors = 0 if workers is None else max(workers, 1)  # 0: one per cluster CPU
        return max(workers or cpus, 1), get_runner(engine, address=address, actors=actors)
    get_runner(engine, address=address)  # the same checks (an --address needs ray)
    n = cpus if workers is None else workers
    return max(n, 1), partial(run_local, in_process=n == 0)


@cli_errors
def build_cache(
    raw: Annotated[
        Path,
        typer.Argument(
            help="Raw release folder: AV1 train/, val/, test_obs/ with data/*.csv; AV2 train/, val/, test/ with <scenario_id>/ folders.",
        ),
    ],
    cache: Annotated[
        str | None,
        typer.Option(
            metavar="ROOT",
            help="Cache root to build into (path or file:// URL); versions live in ROOT/v-<id>. Required.",
        ),
    ] = None,
    maps: Annotated[
        Path | None,
        typer.Option(
            help="Folder of city vector-map XML files (AV1 only; AV2 scenarios carry their own).",
            show_default="none",
        ),
    ] = None,
    input_format: Annotated[
        str,
        typer.Option(
            "--format", help="av1, av2, or auto (the config file's, else detected from RAW)."
        ),
    ] = "auto",
    split: Annotated[
        list[str] | None,
        typer.Option(help="Split(s) to build.", show_default="all found"),
    ] = None,
    workers: Annotated[
        int | None,
        typer.Option(
            min=0,
            help="Worker processes; 0 = in this process. Ray: actors (at least one; default one per cluster CPU).",
            show_default="one per CPU",
        ),
    ] = None,
    scenes_per_shard: Annotated[
        int | None,
        typer.Option(min=1, help="Scenes per shard.", show_default=str(DEFAULTS.scenes_per_shard)),
    ] = None,
    augment_variants: Annotated[
        int | None,
        typer.Option(
            min=0,
            help="Cached augmentation variants per scene.",
            show_default=str(DEFAULTS.augment.variants),
        ),
    ] = None,
    config: Annotated[
        Path | None,
        typer.Option(help="JSON file of a CacheConfig.", show_default="none"),
    ] = None,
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
            help="Ray cluster to use (auto, HOST:6379, ray://HOST:10001).",
            show_default="start Ray locally",
        ),
    ] = None,
) -> None:
    """Build (or resume) the cache version defined by the inputs and config.

    bytes/scene: every byte of a split's shard folders on disk (array chunks, Zarr metadata and each shard's shard.json sidecar) divided by its scenes.
    """
    command = "ftgn-prep build-cache"
    root = cache_option(cache, command)
    existing_folder(raw, "raw data folder")
    if maps is not None:
        existing_folder(maps, "map folder")
    if config is not None:
        existing_file(config, "config file")
    out_root = cache_to_build(root)
    cfg = load_config(config, scenes_per_shard, augment_variants, input_format, raw)
    n_workers, runner = workers_and_runner(engine, workers, address)
    progress = BuildProgress()

    def on_plan(plan: BuildPlan, previous: list[str]) -> None:
        console.print(f"version [bold]{plan.version_root.name}[/] → {plan.version_root}")
        if previous:
            console.print(
                "[yellow]a different version exists under this root; building a new one:[/]"
            )
            for why in previous:
                console.print(f"  - {why}")
        progress.start(sum(len(t.files) for t in plan.tasks))

    try:
        report = run_build(
            raw, maps, out_root, splits=split, workers=n_workers, config=cfg,
            refuse_new_version=no_new_version, on_plan=on_plan, on_shard=progress.on_shard,
            runner=runner,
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
        f"[green]{state_word}[/] {report.scenes} scene{'' if report.scenes == 1 else 's'} in "
        f"{report.seconds:.1f} s → {report.version_root}"
    )


def misplaced_input_hint(raw: Path) -> str | None:
    """What a folder given as the release root RAW is instead, when it holds no split folder of
    inputs but is a recognizable other thing: an ftgn cache, one split's ``data/`` folder or one
    split's folder; else None (``detect_format`` then says what it looked for)."""
    if not raw.is_dir() or any(next(raw.glob(f"{d}/*"), None) and (raw / d).is_dir()
                               for d in ("train", "val", "test", "test_obs")):  # fmt: skip
        return None
    if (
        (raw / "LATEST").is_file()
        or next(raw.glob("v-*/manifest.json"), None)
        or (raw / "manifest.json").is_file()
    ):
        return (
            "is an ftgn cache (it holds a manifest); build-cache reads raw Argoverse data: "
            "pass the release root RAW (RAW/train/data/*.csv, RAW/val/data/*.csv)"
        )
    if next(raw.glob("*.csv"), None) is not None:
        in_data = raw.name == "data"
        split, root = (raw.parent.name, raw.parent.parent) if in_data else (raw.name, raw.parent)
        return (f"holds CSVs itself: this is one split's {'data/ ' if in_data else ''}folder; "
                f"pass the release root RAW (RAW/{split}/data/*.csv), here {root}")  # fmt: skip
    if next(raw.glob("data/*.csv"), None) is not None:
        return (f"holds data/*.csv: this is one split's folder; pass the release root RAW "
                f"(RAW/{raw.name}/data/*.csv), here {raw.parent}")  # fmt: skip
    if next(raw.glob("scenario_*.parquet"), None) or next(raw.glob("*/scenario_*.parquet"), None):
        return ("holds Argoverse 2 scenarios itself: this is one split's folder or one "
                "scenario's; pass the release root RAW (RAW/train/<id>/scenario_<id>.parquet)")  # fmt: skip
    return None
