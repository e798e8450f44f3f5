"""Summary statistics of a cache version, computed from the decoded shard columns.

Per-scene quantities come straight from the count arrays (``scene_num_agents``, ``lane_num_points``,
``frame_num_edges`` ...) with numpy reductions, one pass per shard and no per-scene Python loop, so
10k scenes take about a second. Only the arrays a statistic needs are decoded (through the one
shard decoder), from any store: a local root or a URL.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterable
from typing import Any

import numpy as np

from ftgn.pipeline.cache import manifest as mf
from ftgn.pipeline.cache.shard import CITY_NAMES, read_columns, shard_bytes
from ftgn.pipeline.cache.store import Store, StoreLike

HIST_BINS = 20
NEEDED = (
    "city", "scene_num_agents", "scene_num_lanes", "frame_num_edges", "agent_num_points",
    "lane_num_points", "agent_xy", "agent_frame", "obs_time_s", "future_xy",
)  # fmt: skip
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


def shard_scene_values(c: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Per-scene values of one shard: counts, AGENT speed (m/s) and future displacement (m)."""
    n_agents = c["scene_num_agents"].astype(np.int64)
    n_lanes = c["scene_num_lanes"].astype(np.int64)
    s = n_agents.shape[0]
    agent_scene = np.repeat(np.arange(s), n_agents)
    lane_scene = np.repeat(np.arange(s), n_lanes)
    a_vec = c["agent_num_points"].astype(np.float64) - 1
    l_vec = c["lane_num_points"].astype(np.float64) - 1
    vectors = np.bincount(agent_scene, a_vec, s) + np.bincount(lane_scene, l_vec, s)
    # The AGENT is each scene's first agent; its last two observed points give the speed.
    a_start = np.concatenate([[0], np.cumsum(n_agents)])
    p_end = np.concatenate([[0], np.cumsum(c["agent_num_points"].astype(np.int64))])
    has = n_agents > 0
    last = p_end[a_start[:-1][has] + 1] - 1
    xy, frame, t_s = c["agent_xy"].astype(np.float64), c["agent_frame"], c["obs_time_s"]
    rows = np.flatnonzero(has)
    dt = t_s[rows, frame[last]].astype(np.float64) - t_s[rows, frame[last - 1]]
    dist = np.linalg.norm(xy[last] - xy[last - 1], axis=1)
    speed = np.full(s, np.nan)
    speed[rows] = np.where(dt > 0, dist / np.where(dt > 0, dt, 1.0), np.nan)
    fut = c["future_xy"]
    disp = np.linalg.norm(fut[:, -1].astype(np.float64), axis=1) if fut.shape[1] else np.zeros(0)
    return {
        "agents": n_agents, "lanes": n_lanes, "vectors": vectors.astype(np.int64),
        "edges": c["frame_num_edges"].astype(np.int64).sum(axis=1), "agent_speed_mps": speed,
        "future_displacement_m": disp,
    }  # fmt: skip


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


def split_stats(version: Store, info: dict[str, Any]) -> dict[str, Any]:
    parts: dict[str, list[np.ndarray]] = {}
    cities: Counter[str] = Counter()
    for shard in info["shards"]:
        cols, _ = read_columns(version, shard["path"], NEEDED)
        for k, v in shard_scene_values(cols).items():
            parts.setdefault(k, []).append(v)
        codes, n = np.unique(cols["city"], return_counts=True)
        cities.update(
            {CITY_NAMES.get(int(a), str(a)): int(b) for a, b in zip(codes, n, strict=True)}
        )
    values = {k: np.concatenate(v) for k, v in parts.items()}
    scenes = int(values["agents"].shape[0]) if values else 0
    size = split_bytes(version, [shard["path"] for shard in info["shards"]])
    out: dict[str, Any] = {
        "scenes": scenes, "shards": len(info["shards"]), "cities": dict(sorted(cities.items())),
        "bytes": size, "bytes_per_scene": bytes_per_scene(size, scenes),
        "per_scene": {k: distribution(values[k]) if values else {"count": 0} for k in PER_SCENE},
    }  # fmt: skip
    for k in ("agent_speed_mps", "future_displacement_m"):
        out[k] = distribution(values[k]) if values else {"count": 0}
    return out


def cache_stats(where: StoreLike) -> dict[str, Any]:
    """JSON-able statistics of a cache version (a version folder or a cache root; a path or a
    URL)."""
    version = mf.find_version(where)
    manifest = mf.read_manifest(version)
    quarantine = manifest["quarantine"]
    return {
        "version": version.name,
        "version_id": manifest["version_id"],
        "path": version.where(),
        "splits": {s: split_stats(version, info) for s, info in sorted(manifest["splits"].items())},
        "quarantine": {
            "total": len(quarantine),
            "by_kind": dict(sorted(Counter(q["kind"] for q in quarantine).items())),
            "by_split": dict(sorted(Counter(q["split"] for q in quarantine).items())),
        },
    }
