"""``make bench``: speed, size and memory of ftgn on generated demo data; prints tables.

Usage: ``python -m bench.run [--scenes N] [--only pipeline,loader,model,scale,views,av2]``. Data and scratch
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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--scenes", type=int, default=10_000, help="demo dataset size")
    parser.add_argument(
        "--only", default="pipeline,loader,model,scale,views", help="sections to run"
    )
    parser.add_argument("--work", type=Path, default=Path(".bench"))
    parser.add_argument(
        "--av2-scenes", type=int, default=200, help="scenes of each dataset in the av2 section"
    )
    args = parser.parse_args()
    sections = set(args.only.split(","))
    args.work.mkdir(exist_ok=True)
    console.print(
        f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} CPUs, Python {platform.python_version()}"
    )
    results: dict[str, list[tuple[str, str, str]]] = {}
    raw = pipeline_bench.ensure_data(args.work, args.scenes)
    if "pipeline" in sections:
        small = pipeline_bench.ensure_data(args.work, max(args.scenes // 10, 100), seed=1)
        results["scene building"] = pipeline_bench.bench_parse_and_build(raw, 2000)
        show("scene building (single core)", results["scene building"])
        results["build-cache"] = pipeline_bench.bench_build_cache(raw, small, args.work)
        show("build-cache", results["build-cache"])
    if sections & {"loader", "model"}:
        try:
            from bench import model_bench
        except ImportError as exc:  # the modeling benchmarks need the model package
            console.print(f"[yellow]skipping model benchmarks: {exc}[/]")
        else:
            if "loader" in sections:
                results["loader"] = model_bench.bench_loader(raw, args.work)
                show("streaming loader", results["loader"])
            if "model" in sections:
                results["training step"] = model_bench.bench_training_step(raw, args.work)
                show("training step (CPU)", results["training step"])
    if "scale" in sections:
        from bench import scale_bench

        # Local 1 → 2 worker scaling is in the build-cache table above.
        rows = scale_bench.bench_ray_vs_local(raw, args.work)
        rows += scale_bench.bench_ddp(raw, args.work)
        results["scaling"] = rows
        show("scaling out (this machine)", rows)
    if "views" in sections:
        from bench import views_bench

        results["views"] = views_bench.bench_views(raw, args.work)
        show("dataset versions and views", results["views"])
    if "av2" in sections:
        from bench import av2_bench

        results["av2"] = av2_bench.bench_av2_build(args.work, args.av2_scenes)
        show("Argoverse 2 build-cache next to Argoverse 1", results["av2"])
    (args.work / "results.json").write_text(json.dumps(results, indent=1))
    console.print(f"results saved to {args.work / 'results.json'}")


if __name__ == "__main__":
    main()
