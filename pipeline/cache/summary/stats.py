"""Summary statistics of a cache version or view, read from its scene index.

The per-scene quantities are the index's columns (``index/columns.py``: counts from the shard's
count arrays, AGENT speed and displacement), so stats decode no shard when the version has an index
file; a version built before there was one gets its index computed in memory (one decode of the
needed arrays per shard). Any store works: a local root or a URL.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterable
from typing import Any

import numpy as np
import polars as pl

from ftgn.pipeline.cache.index.columns import scenes_of
from ftgn.pipeline.cache.index.columns import shard_scene_values as shard_scene_values
from ftgn.pipeline.cache.index.scene_index import index_table
from ftgn.pipeline.cache.read.shard_sources import shard_sources
from ftgn.pipeline.cache.store import manifest as mf
from ftgn.pipeline.cache.store.backends import Store, StoreLike
from ftgn.pipeline.cache.store.shard_layout import shard_bytes

HIST_BINS = 20
PER_SCENE = ("agents", "lanes", "vectors", "edges")
BYTES_PER_SCENE = (
    "bytes/scene: every byte of a split's shard folders on disk (array chunks, Zarr metadata and "
    "each shard's shard.json sidecar) divided by its scenes."
)
"""The definition that ``build-cache`` and ``stats`` state in their help; both compute it as
``bytes_per_scene(split_bytes(version, shard_paths), scenes)``."""


def split_bytes(version: StoreLike, shard_paths: Iterable[str]) -> int:
    """Bytes of a split on disk: its shard folders, sidecars included (:func:`shard_bytes`)."""
    return sum(shard_bytes(version, path) for path in shard_paths)


def bytes_per_scene(split_size: int, scenes: int) -> float | None:
    """:data:`BYTES_PER_SCENE` from a split's :func:`split_bytes` (None for no scenes)."""
    return split_size / scenes if scenes else None


_COLUMN = {"agents": "num_agents", "lanes": "num_lanes", "vectors": "num_vectors",
           "edges": "num_edges", "agent_speed_mps": "agent_speed_mps",
           "future_displacement_m": "future_displacement_m"}  # fmt: skip
"""Statistic → the index column it summarizes."""


def distribution(values: np.ndarray, bins: int = HIST_BINS) -> dict[str, Any]:
    """min / median / p95 / max / mean and a histogram over [min, max] (JSON-able)."""
    v = np.asarray(values, np.float64)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return {"count": 0}
    lo, hi = float(v.min()), float(v.max())
    counts, edges = np.histogram(v, bins=bins, range=(lo, hi if hi > lo else lo + 1.0))
    q50, q95 = np.percentile(v, [50, 95])
    return {
        "count": int(v.size), "min": lo, "median": float(q50), "p95": float(q95), "max": hi,
        "mean": float(v.mean()), "hist": {"edges": edges.tolist(), "counts": counts.tolist()},
    }  # fmt: skip


def split_stats(
    version: Store, manifest: dict[str, Any], split: str, table: pl.DataFrame
) -> dict[str, Any]:
    """Statistics of one split from its rows of the scene index ``table``."""
    info = manifest["splits"][split]
    rows = scenes_of(table, split)
    scenes = rows.height
    values = {k: rows[c].cast(pl.Float64).fill_null(np.nan).to_numpy() for k, c in _COLUMN.items()}
    cities = Counter(rows["city"].to_list())
    # Each shard where it lives: a view's shards are those of its source versions.
    size = sum(
        shard_bytes(src.store, shard["path"])
        for shard, src in zip(info["shards"], shard_sources(version, manifest, split), strict=True)
    )
    out: dict[str, Any] = {
        "scenes": scenes, "shards": len(info["shards"]), "cities": dict(sorted(cities.items())),
        "bytes": size, "bytes_per_scene": bytes_per_scene(size, scenes),
        "per_scene": {k: distribution(values[k]) for k in PER_SCENE},
    }  # fmt: skip
    for k in ("agent_speed_mps", "future_displacement_m"):
        out[k] = distribution(values[k])
    for k in ("agent_turns", "agent_stops"):  # scenes where it holds (schemas/derived/...)
        out[k] = int(rows[k].sum())
    return out


def cache_stats(where: StoreLike) -> dict[str, Any]:
    """JSON-able statistics of a cache version (a version folder or a cache root; a path or a
    URL)."""
    version = mf.find_version(where)
    manifest = mf.read_manifest(version)
    table = index_table(version, manifest)
    quarantine = manifest["quarantine"]
    return {
        "version": version.name,
        "version_id": manifest["version_id"],
        "path": version.where(),
        "splits": {s: split_stats(version, manifest, s, table) for s in sorted(manifest["splits"])},
        "quarantine": {
            "total": len(quarantine),
            "by_kind": dict(sorted(Counter(q["kind"] for q in quarantine).items())),
            "by_split": dict(sorted(Counter(q["split"] for q in quarantine).items())),
        },
    }
