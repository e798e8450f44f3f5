"""What ``verify`` checks beyond the shards: the scene index, and a view's sources and lineage.

Each function appends one line per problem (or warning) to the list it is handed, naming the file
or the shard, so ``verify/check.py`` reports them with its own.
"""

from __future__ import annotations

from typing import Any

import polars as pl

from ftgn.errors import CacheError
from ftgn.pipeline.cache.index import columns as ix
from ftgn.pipeline.cache.read.shard_sources import is_view, listed_shards
from ftgn.pipeline.cache.store import manifest as mf
from ftgn.pipeline.cache.store.backends import Store

Home = tuple[Store, dict[str, Any], str, int, mf.ShardEntry, str]
"""Where a shard lives: (store, its manifest, its split and position there, its entry there,
the prefix that names the store in messages: ``""`` or ``"<source>/"``)."""


def read_index(
    version: Store, manifest: dict[str, Any], problems: list[str], warnings: list[str]
) -> pl.DataFrame | None:
    """The version's index table; None after a problem, or with a warning for a version that
    has none (a view must have one)."""
    try:
        table = ix.read_index(version, manifest)
    except CacheError as exc:
        problems.append(str(exc))
        return None
    if table is None:
        message = f"{version.where(ix.INDEX_FILE)}: no scene index"
        if is_view(manifest):
            problems.append(f"{message}; a view needs one")
        else:
            warnings.append(f"{message} (make one with `ftgn-prep index --cache`)")
    return table


def check_index_layout(
    version: Store, manifest: dict[str, Any], index: pl.DataFrame, problems: list[str]
) -> None:
    """The index's splits are the manifest's and its quarantined rows are the manifest's
    quarantine (the scene rows are compared with the shards as they decode)."""
    where = version.where(ix.INDEX_FILE)
    splits = sorted(set(index["split"].to_list()))
    if not set(splits) <= set(manifest["splits"]):
        problems.append(f"{where}: splits {splits}; the manifest has {sorted(manifest['splits'])}")
    bad = index.filter(pl.col("quarantined"))
    got = sorted(zip(bad["split"], bad["source_file"], bad["quarantine_kind"], strict=True))
    listed = sorted((q["split"], q["file"], q["kind"]) for q in manifest["quarantine"])
    if got != listed:
        problems.append(f"{where}: lists {len(got)} quarantined inputs; the manifest {len(listed)}")


def check_lineage(
    version: Store, manifest: dict[str, Any], sources: dict[str, Any], warnings: list[str]
) -> None:
    """A lineage parent the view does not read from may be gone or replaced: a warning."""
    root = version.parent()
    for parent in manifest["parents"]:
        if parent["name"] in sources:
            continue
        what = f"parent {parent['name']!r} of view {version.name!r}"
        try:
            theirs = mf.read_manifest(root.child(parent["name"]))
        except CacheError:
            warnings.append(f"{what} is missing (the view reads its sources, so it still reads)")
            continue
        if theirs["version_id"] != parent["version_id"]:
            warnings.append(f"{what} was replaced by another selection since the view was made")


def shard_home(
    version: Store, manifest: dict[str, Any], split: str, position: int,
    sources: dict[str, Any], problems: list[str],
) -> Home | None:  # fmt: skip
    """Where shard ``position`` of ``split`` lives (:data:`Home`); None after a problem (a view's
    shard that its source does not list as the view recorded it)."""
    if not is_view(manifest):
        return version, manifest, split, position, mf.shard_entries(manifest, split)[position], ""
    e = manifest["splits"][split]["shards"][position]
    store, theirs = sources[e["source"]]
    found = listed_shards(theirs).get(e["path"])
    same = found is not None and (found[2]["checksum"], found[2]["num_scenes"]) == (
        e["checksum"], e["source_scenes"]
    )  # fmt: skip
    if found is None or not same:
        problems.append(f"{e['source']}/{e['path']}: the view records it with other checksums "
                        f"or scene count than version {e['source']!r} lists")  # fmt: skip
        return None
    their_split, their_position, _ = found
    entry = mf.shard_entries(theirs, their_split)[their_position]
    return store, theirs, their_split, their_position, entry, f"{e['source']}/"
