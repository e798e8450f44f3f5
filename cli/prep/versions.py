"""``ftgn-prep versions``: the dataset versions under a cache root."""

from __future__ import annotations

from typing import Annotated

import typer
from rich.table import Table

from ftgn.cli.common import cli_errors, console
from ftgn.cli.prep.lineage import version_tree_view
from ftgn.errors import CacheError
from ftgn.pipeline.cache import manifest as mf
from ftgn.pipeline.cache.lineage import version_tree
from ftgn.pipeline.cache.store import as_store


@cli_errors
def versions(
    root: Annotated[str, typer.Argument(help="Cache root: a path or a URL (s3://, ...).")],
    tree: Annotated[
        bool,
        typer.Option(
            "--tree", help="Show versions with the views made from them, their sizes and dates."
        ),
    ] = False,
) -> None:
    """List every complete version under ROOT (the LATEST one marked)."""
    store = as_store(root)
    if tree:
        console.print(version_tree_view(f"cache {store.where()}", version_tree(store)))
        return
    found = mf.list_versions(store)
    if not found:
        raise CacheError("no cache versions here", path=store.where())
    latest = mf.read_latest(store)
    table = Table(title=f"cache versions in {store.where()}")
    for col in ("", "version", "code", "splits (scenes)", "quarantined", "variants", "shard size"):
        table.add_column(col)
    for v in found:
        m = mf.read_manifest(v)
        splits = ", ".join(f"{s} {info['scenes']}" for s, info in sorted(m["splits"].items()))
        table.add_row(
            "*" if v.name == latest else "", v.name, m["code_version"], splits,
            str(len(m["quarantine"])), str(m["config"]["augment"]["variants"]),
            str(m["config"]["scenes_per_shard"]),
        )  # fmt: skip
    console.print(table)
