"""The shard layout: scene records → the flat arrays and attributes of one shard, and the
shard written as a Zarr v3 group (:mod:`~ftgn.pipeline.cache.store.zarr_v3`).

Layout and dtypes come from ``schemas/shard_v2.json``. Ragged levels are flat arrays whose per-item
counts live in the parent level; every array is a single chunk so a reader decodes a whole shard
with one call per array and slices in numpy (:mod:`~ftgn.pipeline.cache.store.shard_decode`).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ftgn.pipeline.cache.store import zarr_v3
from ftgn.pipeline.cache.store.backends import StoreLike, as_store
from ftgn.pipeline.records import SceneRecord
from ftgn.schemas import load_schema

SHARD_SCHEMA = load_schema("shard_v2")
SCHEMA_VERSION: int = SHARD_SCHEMA["version"]
ARRAYS: dict[str, dict[str, Any]] = SHARD_SCHEMA["arrays"]
CITY_CODES: dict[str, int] = SHARD_SCHEMA["enums"]["city"]
CITY_NAMES: dict[int, str] = {v: k for k, v in CITY_CODES.items()}
SHARD_INFO = "shard.json"
"""Sidecar written last inside a shard: its scene ids, checksums and counts."""
SHARD_KIND = "ftgn-shard"
"""The ``schema`` attribute of every shard group."""


def shard_bytes(where: StoreLike, rel: str = "") -> int:
    """A shard's size: every byte of its folder on disk (array chunks, Zarr metadata and the
    :data:`SHARD_INFO` sidecar). The one definition behind the manifest's per-shard ``bytes``
    and every bytes-per-scene figure (``ftgn.pipeline.cache.summary.stats.bytes_per_scene``)."""
    return sum(as_store(where).files(rel).values())


def _text(items: Sequence[str]) -> np.ndarray:
    return np.frombuffer("\n".join(items).encode("utf-8"), np.uint8)


def untext(blob: np.ndarray, *, errors: str = "strict") -> list[str]:
    """The strings of a text array (UTF-8, newline-joined); ``errors`` as for ``bytes.decode``."""
    return blob.tobytes().decode("utf-8", errors=errors).split("\n") if blob.size else []


def scene_columns(
    scenes: Sequence[SceneRecord],
    aug_scale: np.ndarray,
    aug_offset: np.ndarray,
    *,
    obs_steps: int,
    future_steps: int,
) -> dict[str, np.ndarray]:
    """Concatenate records into the flat arrays of the shard schema (pure).

    A shard whose files were all quarantined has no scenes; its arrays are then empty but keep
    their inner shapes.
    """

    def stack(values: list[np.ndarray], inner: tuple[int, ...]) -> np.ndarray:
        return np.stack(values) if values else np.zeros((0, *inner))

    def cat(name: str, dtype: str) -> np.ndarray:
        parts = [np.asarray(getattr(s, name)) for s in scenes]
        return np.concatenate(parts).astype(dtype, copy=False) if parts else np.zeros(0, dtype)

    cols: dict[str, np.ndarray] = {
        "scene_id": _text([s.scene_id for s in scenes]),
        "city": np.array([CITY_CODES[s.city] for s in scenes], np.int8),
        "origin_city_xy": stack([s.origin_city_xy for s in scenes], (2,)).astype(np.float64),
        "rotation_rad": np.array([s.rotation_rad for s in scenes], np.float64),
        "start_timestamp_s": np.array([s.start_timestamp_s for s in scenes], np.float64),
        "obs_time_s": stack([s.obs_time_s for s in scenes], (obs_steps,)).astype(np.float32),
        "future_xy": stack([s.future_xy for s in scenes], (future_steps, 2)).astype(np.float32),
        "scene_num_agents": np.array([s.num_agents for s in scenes], np.uint16),
        "scene_num_lanes": np.array([s.num_lanes for s in scenes], np.uint16),
        "frame_num_edges": stack([np.diff(s.edge_offsets) for s in scenes], (obs_steps,)).astype(
            np.uint16
        ),
        "agent_kind": cat("agent_kind", "int8"),
        "agent_object_type": cat("agent_object_type", "int8"),
        "agent_category": cat("agent_category", "int8"),
        "agent_num_points": np.concatenate(
            [np.zeros(0, np.int64)] + [np.diff(s.agent_offsets) for s in scenes]
        ).astype(np.uint8),
        "agent_track_id": _text([t for s in scenes for t in s.agent_track_id]),
        "agent_xy": cat("agent_xy", "float32").reshape(-1, 2),
        "agent_frame": cat("agent_frame", "uint8"),
        "lane_id": cat("lane_id", "int64"),
        "lane_num_points": np.concatenate(
            [np.zeros(0, np.int64)] + [np.diff(s.lane_offsets) for s in scenes]
        ).astype(np.uint8),
        "lane_turn": cat("lane_turn", "int8"),
        "lane_intersection": cat("lane_intersection", "int8"),
        "lane_traffic_control": cat("lane_traffic_control", "int8"),
        **lane_label_columns(scenes),
        "lane_xy": cat("lane_xy", "float32").reshape(-1, 2),
        "edge_src": cat("edge_src", "int16"),
        "edge_dst": cat("edge_dst", "int16"),
        "aug_scale": aug_scale.astype(np.float32),
        "aug_offset": aug_offset.astype(np.float32),
    }
    return cols


def lane_label_columns(scenes: Sequence[SceneRecord]) -> dict[str, np.ndarray]:
    """``lane_type``, ``lane_left_mark``, ``lane_right_mark`` over the scenes' lanes."""
    labels = [s.lane_labels() for s in scenes]
    return {
        name: np.concatenate([np.zeros(0, np.int8)] + [lab[k] for lab in labels]).astype(np.int8)
        for k, name in enumerate(("lane_type", "lane_left_mark", "lane_right_mark"))
    }


def shard_attrs(
    *, version_id: str, split: str, index: int, obs_steps: int, future_steps: int,
    augment_variants: int,
) -> dict[str, Any]:  # fmt: skip
    """The attributes of a shard group: what a reader checks before it trusts the arrays."""
    return {
        "schema": SHARD_KIND, "schema_version": SCHEMA_VERSION, "version_id": version_id,
        "split": split, "index": index, "obs_steps": obs_steps, "future_steps": future_steps,
        "augment_variants": augment_variants,
    }  # fmt: skip


def schema_dtype(name: str) -> np.dtype:
    """The little-endian dtype of shard array ``name``."""
    dtype: np.dtype = np.dtype(ARRAYS[name]["dtype"]).newbyteorder("<")
    return dtype


def write_shard(
    path: Path, columns: dict[str, np.ndarray], attrs: dict[str, Any], level: int
) -> None:
    """Write every column of the schema, cast to its dtype, as a one-chunk array of a new
    Zarr v3 group at ``path`` (a fresh folder): the files zarr 3 writes for the same arrays."""
    arrays = {n: np.ascontiguousarray(columns[n], dtype=schema_dtype(n)) for n in ARRAYS}
    zarr_v3.write_group(path, arrays, attrs, level)
