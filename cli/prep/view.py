"""``ftgn-prep view``: a new dataset version that selects scenes of others, copying no shard."""

from __future__ import annotations

import json
from typing import Annotated

import typer
from rich.table import Table

from ftgn.cli.exit_codes import cli_errors
from ftgn.cli.options import cache_to_read
from ftgn.cli.terminal import console
from ftgn.pipeline.cache.views.make import ViewSpec, make_view


@cli_errors
def view(
    cache: Annotated[
        list[str],
        typer.Option(
            help="Parent: a cache root (its LATEST version), a version or a view folder. Repeat to merge versions of one config built from different raw folders (same-named splits are concatenated in this order)."
        ),
    ],
    name: Annotated[
        str, typer.Option(help="The view's folder name, next to the versions in the cache root.")
    ],
    split: Annotated[
        list[str] | None,
        typer.Option(help="Keep only this split (repeat for several).", show_default="every split"),
    ] = None,
    merge: Annotated[
        str | None,
        typer.Option(
            help="Comma-separated splits to merge into one split named by --as, in this order (e.g. train,val).",
            show_default="none",
        ),
    ] = None,
    merge_as: Annotated[
        str | None,
        typer.Option("--as", help="The merged split's name (e.g. trainval).", show_default="none"),
    ] = None,
    where: Annotated[
        str | None,
        typer.Option(
            help="Polars SQL condition over the scene index, e.g. \"city = 'PIT' AND agent_speed_mps > 5\" (columns: schemas/derived/scene_index_v1.json).",
            show_default="every scene",
        ),
    ] = None,
    sample: Annotated[
        float | None,
        typer.Option(
            help="Keep this fraction F of the scenes: those whose hash of (--seed, scene id) falls below it; the same for everyone. F = 0 is refused (a view of no scene).",
            min=0.0,
            max=1.0,
            show_default="1 (all)",
        ),
    ] = None,
    seed: Annotated[int, typer.Option(min=0, help="Seed of --sample.")] = 0,
    first: Annotated[
        int | None,
        typer.Option(
            min=0, help="Keep exactly the first N scenes of each split.", show_default="all"
        ),
    ] = None,
    overwrite: Annotated[
        bool,
        typer.Option(
            "--overwrite", help="Replace a view of this name that selects something else."
        ),
    ] = False,
    json_out: Annotated[bool, typer.Option("--json", help="Print the result as JSON.")] = False,
) -> None:
    """Make a view: --split, --merge/--as, --where, --sample, --first apply in that order to the
    parents' scene indexes; the view references their shards (no shard is copied)."""
    spec = ViewSpec(
        splits=tuple(split) if split else None,
        merge=tuple(s.strip() for s in merge.split(",")) if merge is not None else None,
        merge_as=merge_as, where=where, sample_fraction=sample, sample_seed=seed, first=first,
    )  # fmt: skip
    report = make_view([cache_to_read(c) for c in cache], name, spec, overwrite=overwrite)
    if json_out:
        typer.echo(json.dumps({"name": report.name, "path": str(report.path),
                               "version_id": report.version_id, "splits": report.splits,
                               "bytes_written": report.bytes_written, "seconds": report.seconds,
                               "up_to_date": report.up_to_date}, indent=1))  # fmt: skip
        return
    console.print(f"view [bold]{report.name}[/] (id {report.version_id[:16]})")
    table = Table()
    table.add_column("split")
    table.add_column("scenes", justify="right")
    for s, n in report.splits.items():
        table.add_row(s, str(n))
    console.print(table)
    if report.up_to_date:
        console.print(f"[green]up to date[/] {report.path}", highlight=False)
    else:
        console.print(
            f"[green]made[/] {report.path}: {report.bytes_written:,} bytes written (no shard "
            f"copied) in {report.seconds:.2f} s",
            highlight=False,
        )
