"""Where a version's shards are read from, and which of their rows.

An ordinary version reads its own shards whole. A view (``views/make.py``) holds no shard: each
entry of its manifest names a *source* version of the same cache root, a shard path in it and,
unless it takes them all, the selected rows. The reader decodes such a shard once (checksums first,
as for any shard) and slices the selected rows out of the flat arrays with :func:`restrict_shard`,
so a view costs one decode per shard, never one per scene, and nothing is copied on disk.

Before a view is read, its sources are resolved: a deleted source, or a folder of that name that
now holds another version, is a :class:`CacheError` that names it (:func:`source_versions`).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from ftgn.errors import CacheError
from ftgn.pipeline.cache.store import manifest as mf
from ftgn.pipeline.cache.store.backends import Store
from ftgn.pipeline.cache.store.shard_decode import ShardData, shard_data
from ftgn.pipeline.cache.store.shard_layout import ARRAYS, untext
from ftgn.pipeline.records import I64

_TEXT_LEVEL = {"scene_id": "scene", "agent_track_id": "agent"}
"""The level whose order a newline-joined text array follows."""


@dataclass(frozen=True, eq=False)
class ShardSource:
    """Where shard entry ``j`` of a split is read from."""

    store: Store
    """The version folder that holds the shard."""
    scenes: int
    """Scenes in the shard itself."""
    rows: I64 | None
    """The rows a view selects, strictly ascending (None: every row)."""


def is_view(manifest: Mapping[str, Any]) -> bool:
    return manifest.get("kind") == "view"


def source_versions(version: Store, manifest: Mapping[str, Any]) -> dict[str, tuple[Store, Any]]:
    """Name → (store, manifest) of each source of the view ``version``; a missing, unreadable or
    replaced source, or one that is itself a view, is a :class:`CacheError` naming it."""
    root, out = version.parent(), {}
    for src in manifest["sources"]:
        name = src["name"]
        store = root.child(name)
        what = f"view {version.name!r} reads the shards of version {name!r}"
        if not store.is_file(mf.MANIFEST):
            raise CacheError(
                f"{what}, which is missing from {root.where()} (deleted?); restore or rebuild "
                "that version, or remake the view",
                path=version.where(),
            )
        try:
            theirs = mf.read_manifest(store)
        except CacheError as exc:
            raise CacheError(f"{what}, which is unreadable ({exc})", path=version.where()) from None
        if theirs["version_id"] != src["version_id"] or is_view(theirs):
            raise CacheError(
                f"{what}, but that folder now holds version {theirs['version_id'][:16]}, not "
                f"{src['version_id'][:16]} (replaced); remake the view",
                path=version.where(),
            )
        out[name] = (store, theirs)
    return out


def listed_shards(manifest: Mapping[str, Any]) -> dict[str, tuple[str, int, dict[str, Any]]]:
    """Shard path → (split, position in the split, manifest entry) of an ordinary version."""
    return {
        s["path"]: (split, j, s)
        for split, info in manifest["splits"].items()
        for j, s in enumerate(info["shards"])
    }


def shard_sources(version: Store, manifest: Mapping[str, Any], split: str) -> list[ShardSource]:
    """Where each shard of ``split`` is read from (a view's sources resolved and checked)."""
    entries = manifest["splits"][split]["shards"]
    if not is_view(manifest):
        return [ShardSource(store=version, scenes=e["num_scenes"], rows=None) for e in entries]
    sources = source_versions(version, manifest)
    listed = {name: listed_shards(m) for name, (_, m) in sources.items()}
    out = []
    for e in entries:
        theirs = listed[e["source"]].get(e["path"])
        if theirs is None or theirs[2]["checksum"] != e["checksum"]:
            how = "does not list" if theirs is None else "lists with another checksum"
            raise CacheError(
                f"view {version.name!r} records shard {e['source']}/{e['path']}, which version "
                f"{e['source']!r} {how}",
                path=version.where(),
            )
        rows = None if e.get("rows") is None else np.asarray(e["rows"], np.int64)
        out.append(ShardSource(store=sources[e["source"]][0], scenes=e["source_scenes"], rows=rows))
    return out


# --------------------------------------------------------------------------- restricting rows


def ranges(starts: np.ndarray, ends: np.ndarray) -> I64:
    """The concatenation of ``arange(starts[i], ends[i])`` (int64), without a Python loop."""
    lengths = (ends - starts).astype(np.int64)
    begin = np.cumsum(lengths) - lengths
    out: I64 = np.arange(int(lengths.sum()), dtype=np.int64) - np.repeat(begin - starts, lengths)
    return out


def level_rows(c: Mapping[str, np.ndarray], rows: I64) -> dict[str, I64]:
    """For each level of the shard schema, the items that belong to scenes ``rows`` (in order),
    from the count arrays in ``c``."""
    agents = c["scene_num_agents"].astype(np.int64)
    lanes = c["scene_num_lanes"].astype(np.int64)

    def take(counts: np.ndarray, parent: I64) -> I64:
        off = np.concatenate([[0], np.cumsum(counts.astype(np.int64))])
        return ranges(off[parent], off[parent + 1])

    out = {"scene": rows, "agent": take(agents, rows), "lane": take(lanes, rows)}
    out["node"] = take(agents + lanes, rows)
    out["edge"] = take(c["frame_num_edges"].astype(np.int64).sum(axis=1), rows)
    if "agent_num_points" in c:
        out["agent_point"] = take(c["agent_num_points"], out["agent"])
    if "lane_num_points" in c:
        out["lane_point"] = take(c["lane_num_points"], out["lane"])
    return out


def restrict_columns(c: Mapping[str, np.ndarray], rows: I64) -> dict[str, np.ndarray]:
    """The shard columns ``c`` (all of the schema's, or a subset with its count arrays) of scenes
    ``rows`` only, as if a shard held just those scenes."""
    take = level_rows(c, rows)
    out = {}
    for name, values in c.items():
        level = ARRAYS[name]["level"]
        if level == "bytes":
            items = untext(values)
            text = "\n".join(items[i] for i in take[_TEXT_LEVEL[name]].tolist())
            out[name] = np.frombuffer(text.encode("utf-8"), np.uint8)
        else:
            out[name] = values[take[level]]
    return out


def restrict_shard(data: ShardData, rows: I64) -> ShardData:
    """``data`` restricted to scenes ``rows``: one slice per array, no decode."""
    return shard_data(restrict_columns(data.columns, rows), data.attrs)
