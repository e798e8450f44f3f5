"""``make bench``: speed, size and memory of ftgn on generated data of both profiles; prints tables.

Usage: ``python -m bench.run [--scenes N] [--dense-scenes N] [--profiles demo,dense]
[--only pipeline,loader,model,busy,scale,views,explore,av2,cli]``. Every section runs on each synth profile (``ftgn-prep
synth --profile``); each printed row names its profile and each table the load average. Data and scratch
caches live in ``.bench/`` (reused between runs). Numbers are for this machine; nothing here is
asserted: targets are printed beside the measurements.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
from pathlib import Path

from rich.console import Console
from rich.table import Table

from bench import pipeline_bench

console = Console()


def show(title: str, rows: list[tuple[str, str, str]]) -> None:
    table = Table(title=title, title_justify="left")
    table.add_column("measurement")
    table.add_column("value", justify="right")
    table.add_column("note")
    for row in rows:
        table.add_row(*row)
    console.print(table)


def _load() -> str:
    """The 1/5/15-minute load averages: every figure is printed next to how busy the machine was."""
    return " ".join(Path("/proc/loadavg").read_text().split()[:3])


Rows = list[tuple[str, str, str]]


def run_profile(
    profile: str, scenes: int, sections: set[str], work: Path
) -> list[tuple[str, Rows]]:
    """Every section's rows on one synth profile's data (``demo`` or ``dense``)."""
    out: list[tuple[str, Rows]] = []
    raw = pipeline_bench.ensure_data(work, scenes, profile=profile)
    small = None
    if sections & {"pipeline", "loader"}:  # the 10x smaller dataset of the RSS rows
        small = pipeline_bench.ensure_data(work, max(scenes // 10, 100), seed=1, profile=profile)
    if "pipeline" in sections:
        assert small is not None
        out.append(
            ("scene building (single core)", pipeline_bench.bench_parse_and_build(raw, 2000))
        )
        out.append(("build-cache", pipeline_bench.bench_build_cache(raw, small, work)))
    if sections & {"loader", "model"}:
        try:
            from bench import model_bench
        except ImportError as exc:  # the modeling benchmarks need the model package
            console.print(f"[yellow]skipping model benchmarks: {exc}[/]")
        else:
            if "loader" in sections:
                out.append(("streaming loader", model_bench.bench_loader(raw, work, small)))
            if "model" in sections:
                step = model_bench.bench_training_step(raw, work, profile=profile)
                out.append(("training step (CPU)", step))
    if "busy" in sections:
        from bench import busy_bench, model_bench

        root = model_bench.ensure_cache(raw, work)
        out.append(("training step on a busy machine", busy_bench.bench_busy(root)))
    if "scale" in sections:
        from bench import scale_bench

        # Local 1 → 2 worker scaling is in the build-cache table above.
        rows = scale_bench.bench_ray_vs_local(raw, work)
        rows += scale_bench.bench_ddp(raw, work)
        out.append(("scaling out (this machine)", rows))
    if "views" in sections:
        from bench import views_bench

        out.append(("dataset versions and views", views_bench.bench_views(raw, work)))
    if "explore" in sections:
        from bench import explore_bench

        out.append(("scene explorer page", explore_bench.bench_explore(raw, work)))
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--scenes", type=int, default=10_000, help="demo dataset size")
    parser.add_argument("--dense-scenes", type=int, default=2_000, help="dense dataset size")
    parser.add_argument(
        "--profiles", default="demo,dense", help="synth profiles to run every section on"
    )
    parser.add_argument(
        "--only",
        default="pipeline,loader,model,busy,scale,views,explore,av2,cli",
        help="sections to run",
    )
    parser.add_argument("--work", type=Path, default=Path(".bench"))
    parser.add_argument(
        "--av2-scenes", type=int, default=200, help="scenes of each dataset in the av2 section"
    )
    args = parser.parse_args()
    sections = set(args.only.split(","))
    args.work.mkdir(exist_ok=True)
    # Parsed maps go to a cache of the benchmark's own (kept between runs, like its data).
    os.environ.setdefault("FTGN_MAP_CACHE", str((args.work / "map-cache").resolve()))
    console.print(
        f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} CPUs, Python {platform.python_version()}"
    )
    results: dict[str, list[tuple[str, str, str]]] = {}
    for profile in args.profiles.split(",") if sections - {"cli", "av2"} else []:
        scenes = args.scenes if profile == "demo" else args.dense_scenes
        console.print(f"[bold]profile {profile}[/] ({scenes:,} scenes; load {_load()})")
        for title, rows in run_profile(profile, scenes, sections, args.work):
            labelled = [(f"{profile}: {m}", v, n) for m, v, n in rows]
            results[f"{profile}: {title}"] = labelled
            show(f"{title} — profile {profile} (load {_load()})", labelled)
    if "cli" in sections:  # no data: the tools' start-up
        from bench import cli_bench

        results["cli"] = cli_bench.bench_cli_startup()
        show(f"command-line start-up (load {_load()})", results["cli"])
    if "av2" in sections:  # its own data, once: AV2 build-cache next to AV1 (demo profile)
        from bench import av2_bench

        results["av2"] = av2_bench.bench_av2_build(args.work, args.av2_scenes)
        show(f"Argoverse 2 build-cache next to Argoverse 1 (load {_load()})", results["av2"])
    (args.work / "results.json").write_text(json.dumps(results, indent=1))
    console.print(f"results saved to {args.work / 'results.json'}")


if __name__ == "__main__":
    main()
