"""``ftgn-prep stats``: what a cache version holds, as tables, JSON or histograms."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.table import Table

from ftgn.cli.exit_codes import cli_errors
from ftgn.cli.options import CacheToRead, cache_option, cache_to_read
from ftgn.cli.terminal import console, err_console
from ftgn.pipeline.cache.summary.stats import PER_SCENE, cache_stats

QUANTITIES = (*((k, f"{k} / scene") for k in PER_SCENE),
              ("agent_speed_mps", "AGENT speed (m/s)"),
              ("future_displacement_m", "AGENT future disp. (m)"))  # fmt: skip


def _dist(split: dict[str, Any], key: str) -> dict[str, Any]:
    dist: dict[str, Any] = split["per_scene"][key] if key in PER_SCENE else split[key]
    return dist


def tables(stats: dict[str, Any]) -> list[Table]:
    splits = Table(title=f"cache {stats['version']}")
    for col in ("split", "scenes", "shards", "cities", "MB", "bytes/scene"):
        splits.add_column(col, justify="left" if col == "cities" else "right")
    for name, s in stats["splits"].items():
        cities = ", ".join(f"{c} {n}" for c, n in s["cities"].items())
        per = f"{s['bytes_per_scene']:,.0f}" if s["bytes_per_scene"] else "-"
        splits.add_row(
            name, str(s["scenes"]), str(s["shards"]), cities, f"{s['bytes'] / 1e6:.2f}", per
        )
    dists = Table(title="per-scene distributions")
    for col in ("split", "quantity", "min", "median", "p95", "max"):
        dists.add_column(col, justify="left" if col in ("split", "quantity") else "right")
    for name, s in stats["splits"].items():
        for key, label in QUANTITIES:
            d = _dist(s, key)
            if d.get("count"):
                dists.add_row(
                    name, label, *(f"{d[q]:.1f}" for q in ("min", "median", "p95", "max"))
                )
    out = [splits, dists]
    q = stats["quarantine"]
    if q["total"]:
        quarantine = Table(title=f"quarantined files ({q['total']})")
        quarantine.add_column("kind")
        quarantine.add_column("files", justify="right")
        for kind, n in q["by_kind"].items():
            quarantine.add_row(kind, str(n))
        out.append(quarantine)
    return out


@cli_errors
def stats(
    cache: CacheToRead = None,
    json_out: Annotated[
        bool, typer.Option("--json", help="Print the statistics as JSON to stdout.")
    ] = False,
    png: Annotated[
        Path | None, typer.Option(help="Also draw the histograms to this PNG.", show_default="none")
    ] = None,
) -> None:
    """Scenes per split and city, per-scene sizes, AGENT speed and displacement, quarantine.

    bytes/scene: every byte of a split's shard folders on disk (array chunks, Zarr metadata and each shard's shard.json sidecar) divided by its scenes.
    """
    command = "ftgn-prep stats"
    location = cache_to_read(cache_option(cache, command))
    result = cache_stats(location)
    if json_out:
        typer.echo(json.dumps(result, indent=1, sort_keys=True))
    else:
        for table in tables(result):
            console.print(table)
        if not result["quarantine"]["total"]:
            console.print("no quarantined files")
    if png is not None:
        from ftgn.pipeline.render import render_histograms

        out = render_histograms(result, png)
        (err_console if json_out else console).print(f"[green]wrote[/] {out}", highlight=False)
