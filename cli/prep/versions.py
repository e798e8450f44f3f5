"""``ftgn-prep versions``: the dataset versions under a cache root."""

from __future__ import annotations

from typing import Annotated

import typer

from ftgn.cli.exit_codes import cli_errors
from ftgn.cli.options import CacheToRead, cache_option, cache_to_read
from ftgn.cli.prep.lineage import version_tree_view
from ftgn.cli.terminal import console
from ftgn.errors import CacheError
from ftgn.pipeline.cache.store import manifest as mf
from ftgn.pipeline.cache.store.backends import as_store
from ftgn.pipeline.cache.summary.lineage import version_tree


@cli_errors
def versions(
    cache: CacheToRead = None,
    tree: Annotated[
        bool,
        typer.Option(
            "--tree", help="Show versions with the views made from them, their sizes and dates."
        ),
    ] = False,
) -> None:
    """List every complete version under the cache root (the LATEST one marked *)."""
    store = as_store(cache_to_read(cache_option(cache, "ftgn-prep versions")))
    if tree:
        console.print(version_tree_view(f"cache {store.where()}", version_tree(store)))
        return
    found = mf.list_versions(store)
    if not found:
        raise CacheError("no cache versions here", path=store.where())
    latest = mf.read_latest(store)
    console.print(f"cache versions in {store.where()} (* = LATEST)", highlight=False)
    for v in found:
        m = mf.read_manifest(v)
        splits = ", ".join(f"{s} {info['scenes']:,}" for s, info in sorted(m["splits"].items()))
        mark = "*" if v.name == latest else " "
        # The name on a line of its own, never shortened: the whole id, at any terminal width.
        console.print(
            f"{mark} [bold]{v.name}[/] ({m.get('format', 'av1')}, code {m['code_version']})",
            highlight=False,
            soft_wrap=True,
        )
        console.print(f"    scenes: {splits}", highlight=False)
        console.print(
            f"    {m['config']['scenes_per_shard']} scenes per shard, "
            f"{m['config']['augment']['variants']} augmentation variants, "
            f"{len(m['quarantine'])} quarantined files",
            highlight=False,
        )
