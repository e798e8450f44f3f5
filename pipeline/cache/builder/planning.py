"""Plan a build: discover and hash the inputs, derive the version id, cut the splits into shards.

A plan is pure data: the shard tasks (each a fixed slice of a split's sorted inputs), the spec
every worker is built from, and the manifest fields that do not depend on the shards. Planning
reads the inputs (to hash them) and writes nothing.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ftgn.pipeline.cache.store.shard_layout import SCHEMA_VERSION
from ftgn.pipeline.cache.store.version_id import (
    code_version,
    file_digest,
    hash_inputs,
    inputs_digest,
    version_dir_name,
    version_id,
)
from ftgn.pipeline.config import CacheConfig, to_dict
from ftgn.pipeline.format_registry import get_format


@dataclass(frozen=True, kw_only=True)
class WorkerSpec:
    """What a worker process needs to build any shard of a plan; small, hashable and picklable,
    it keys the per-process worker cache (``worker.worker_for``)."""

    format: str
    map_files: tuple[tuple[str, str, str], ...]
    """(city, absolute path, sha256) of every shared map file: a map changed in place is a new
    spec, so a long-lived process never builds with the map it parsed before."""
    max_points: int
    """Lane centerlines are resampled to at most this many points."""

    def map_paths(self) -> dict[str, Path]:
        return {city: Path(path) for city, path, _ in self.map_files}


@dataclass(frozen=True, kw_only=True)
class ShardTask:
    split: str
    index: int
    files: tuple[str, ...]
    """Absolute input paths, in shard order."""
    rel_files: tuple[str, ...]
    """The same paths relative to the raw root (as recorded in sidecars)."""
    version_root: str
    version_id: str
    code_version: str
    """The planner's code version: a worker whose code differs refuses the task."""
    config: CacheConfig

    @property
    def name(self) -> str:
        return f"shard-{self.index:05d}.zarr"

    @property
    def rel_path(self) -> str:
        return f"{self.split}/{self.name}"


@dataclass(frozen=True, kw_only=True)
class BuildPlan:
    version_id: str
    version_root: Path
    manifest_base: dict[str, Any]
    """The manifest less its shards and quarantine (``manifest.write_manifest`` adds them)."""
    tasks: tuple[ShardTask, ...]
    worker: WorkerSpec
    source_hashes: dict[str, str] = field(default_factory=dict)
    """Input (raw-relative path) → its content hash, as the scene index records it
    (``source_sha256``); taken while planning so the index does not read the inputs again."""


def plan_build(
    raw: Path, maps_dir: Path | None, out_root: Path, splits: Sequence[str] | None,
    config: CacheConfig, workers: int = 1,
) -> BuildPlan:  # fmt: skip
    """Discover and hash the inputs, derive the version id and cut the splits into shards.

    Every file of an input (AV1: the CSV; AV2: the parquet and its local map) is hashed; shared
    city maps (AV1, ``maps_dir``) are hashed once. ``maps_dir`` may be None for AV2.
    """
    raw, out_root = Path(raw).resolve(), Path(out_root)
    fmt = get_format(config.format)
    inputs = fmt.discover(raw, splits)
    map_paths = fmt.map_files(None if maps_dir is None else Path(maps_dir))
    parts = {p: fmt.input_files(p) for files in inputs.values() for p in files}
    all_files = [f for files in parts.values() for f in files]
    # Raw-relative names, made once (pathlib's relative_to: ~5 us a call, five calls a file).
    name = {p: p.relative_to(raw).as_posix() for p in {*all_files, *parts}}
    digests = hash_inputs(all_files, workers)
    file_hash = {name[p]: d for p, d in zip(all_files, digests, strict=True)}
    map_hash = {city: file_digest(p) for city, p in map_paths.items()}
    hashed = dict(file_hash)
    hashed.update({f"maps/{p.name}": map_hash[c] for c, p in map_paths.items()})
    code = code_version()
    vid = version_id(hashed, config, SCHEMA_VERSION, code)
    vroot = out_root / version_dir_name(vid)
    m = config.scenes_per_shard
    tasks = []
    for split, files in inputs.items():
        rel = [name[p] for p in files]
        for j, lo in enumerate(range(0, len(files), m)):
            tasks.append(
                ShardTask(
                    split=split, index=j, files=tuple(str(p) for p in files[lo : lo + m]),
                    rel_files=tuple(rel[lo : lo + m]), version_root=str(vroot), version_id=vid,
                    code_version=code, config=config,
                )
            )  # fmt: skip

    def split_digest(files: list[Path]) -> str:
        rels = (name[x] for p in files for x in parts[p])
        return inputs_digest({r: file_hash[r] for r in rels})

    base = {
        "version_id": vid,
        "code_version": code,
        "shard_schema_version": SCHEMA_VERSION,
        "format": fmt.name,
        "config": to_dict(config),
        "inputs": {
            "maps": {c: {"file": p.name, "sha256": map_hash[c]} for c, p in map_paths.items()},
            "splits": {s: {"files": len(f), "digest": split_digest(f)} for s, f in inputs.items()},
        },
    }
    worker = WorkerSpec(
        format=fmt.name,
        map_files=tuple((c, str(p), map_hash[c]) for c, p in sorted(map_paths.items())),
        max_points=config.scene.max_lane_points,
    )

    def source_hash(files: list[Path]) -> str:
        """One file's hash, or the digest of an input's several files (AV2: parquet + map)."""
        rels = [name[f] for f in files]
        return (
            file_hash[rels[0]] if len(rels) == 1 else inputs_digest({r: file_hash[r] for r in rels})
        )

    sources = {name[p]: source_hash(fs) for p, fs in parts.items()}
    return BuildPlan(
        version_id=vid,
        version_root=vroot,
        manifest_base=base,
        tasks=tuple(tasks),
        worker=worker,
        source_hashes=sources,
    )
