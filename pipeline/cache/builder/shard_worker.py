"""Build one shard end to end, in whichever process runs it (a local pool worker, a Ray actor).

A :class:`ShardWorker` is handed its map store; :func:`worker_for` makes one from a small frozen
:class:`WorkerSpec` (the map store comes from the format object, ``open_maps``) and keeps it for
the process, so the maps are parsed once per process. Every engine calls
:func:`run_task` (or ``worker_for(spec).build``), so every engine writes the same bytes.

A shard's content depends only on its files, the config and the code: the worker refuses a task
planned under another code version (ftgn edited, or another install, while a build runs), so one
version id never names shards of two codes. A shard is written under a temporary name,
checksummed, given its sidecar and renamed; the sidecar lets a rerun keep it (``finished_shard``).
"""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import time
from collections import Counter
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from ftgn import atomic
from ftgn.errors import CacheError, InputError
from ftgn.pipeline.augment import derive_params
from ftgn.pipeline.cache.builder.planning import ShardTask, WorkerSpec
from ftgn.pipeline.cache.store.backends import LocalStore
from ftgn.pipeline.cache.store.checksum import combined_checksum, shard_checksums
from ftgn.pipeline.cache.store.shard_layout import (
    SHARD_INFO,
    scene_columns,
    shard_attrs,
    shard_bytes,
    write_shard,
)
from ftgn.pipeline.cache.store.version_id import code_version
from ftgn.pipeline.format_registry import get_format
from ftgn.pipeline.maps import MapStore
from ftgn.pipeline.records import SceneRecord


@dataclass(frozen=True, kw_only=True)
class ShardResult:
    split: str
    index: int
    path: str
    scene_ids: tuple[str, ...]
    cities: dict[str, int]
    checksums: dict[str, str]
    checksum: str
    quarantine: tuple[dict[str, str], ...]
    bytes: int
    seconds: float
    reused: bool = False

    @property
    def num_scenes(self) -> int:
        return len(self.scene_ids)

    def to_sidecar(self) -> dict[str, Any]:
        """The result as its sidecar records it: no timings, so a sidecar is content and is
        byte-identical across builds."""
        return {
            "split": self.split, "index": self.index, "path": self.path,
            "scene_ids": list(self.scene_ids), "cities": self.cities,
            "checksums": self.checksums, "checksum": self.checksum,
            "quarantine": list(self.quarantine), "bytes": self.bytes,
        }  # fmt: skip

    @classmethod
    def from_sidecar(cls, side: dict[str, Any]) -> ShardResult:
        return cls(
            split=side["split"], index=side["index"], path=side["path"],
            scene_ids=tuple(side["scene_ids"]), cities=side["cities"],
            checksums=side["checksums"], checksum=side["checksum"],
            quarantine=tuple(side["quarantine"]), bytes=side["bytes"], seconds=0.0, reused=True,
        )  # fmt: skip


class ShardWorker:
    """Builds whole shards with the map store it is handed (the city maps of AV1; empty for AV2,
    whose scenarios carry their own)."""

    def __init__(self, maps: MapStore) -> None:
        self.maps = maps
        self.code_version = code_version()
        """This process's code version, taken when the worker is made (after its imports)."""

    def build(self, task: ShardTask) -> ShardResult:
        """Build one shard; a failed write (a full disk) leaves no temporary folder and raises a
        :class:`CacheError`, as does a task planned under another code version."""
        if task.code_version != self.code_version:
            raise CacheError(
                f"worker process {os.getpid()} runs ftgn code version {self.code_version}, the "
                f"build was planned with {task.code_version} (ftgn changed while it ran); rerun "
                "to build the version of the current code",
                path=Path(task.version_root),
            )
        try:
            return self._write(task)
        except OSError as exc:
            split_dir = Path(task.version_root) / task.split
            shutil.rmtree(split_dir / _tmp_name(task), ignore_errors=True)
            raise CacheError(
                f"cannot write the shard ({exc.strerror or exc}); free space, then rerun to resume",
                path=split_dir / task.name,
            ) from exc

    def scenes(self, task: ShardTask) -> tuple[list[SceneRecord], list[dict[str, str]]]:
        """Scene records of a shard's good files and quarantine entries for the bad ones."""
        cfg = task.config.scene
        fmt = get_format(task.config.format)
        scenes: list[SceneRecord] = []
        bad: list[dict[str, str]] = []
        for path, rel in zip(task.files, task.rel_files, strict=True):
            try:
                scenes.append(fmt.read_scene(Path(path), task.split, cfg, self.maps))
            except InputError as exc:  # read_scene names the file (formats.naming_file)
                bad.append({"split": task.split, "file": rel, "kind": exc.kind, "reason": str(exc)})
        return scenes, bad

    def _write(self, task: ShardTask) -> ShardResult:
        t0 = time.perf_counter()
        scenes, bad = self.scenes(task)
        aug, scene_cfg = task.config.augment, task.config.scene.for_split(task.split)
        scales, offsets = [], []
        for s in scenes:
            nvec = np.concatenate([np.diff(s.agent_offsets) - 1, np.diff(s.lane_offsets) - 1])
            sc, off = derive_params(s.scene_id, nvec, aug)
            scales.append(sc)
            offsets.append(off)
        k = aug.variants
        columns = scene_columns(
            scenes,
            np.stack(scales) if scales else np.zeros((0, k), np.float32),
            np.concatenate(offsets) if offsets else np.zeros((0, k, 2), np.float32),
            obs_steps=scene_cfg.obs_steps,
            future_steps=scene_cfg.future_steps,
        )
        split_dir = Path(task.version_root) / task.split
        split_dir.mkdir(parents=True, exist_ok=True)
        final, tmp = split_dir / task.name, split_dir / _tmp_name(task)
        if tmp.exists():
            shutil.rmtree(tmp)
        attrs = shard_attrs(
            version_id=task.version_id, split=task.split, index=task.index,
            obs_steps=scene_cfg.obs_steps, future_steps=scene_cfg.future_steps,
            augment_variants=k,
        )  # fmt: skip
        write_shard(tmp, columns, attrs, task.config.compression_level)
        checksums = shard_checksums(LocalStore(tmp), "")
        result = ShardResult(
            split=task.split,
            index=task.index,
            path=task.rel_path,
            scene_ids=tuple(s.scene_id for s in scenes),
            cities=dict(sorted(Counter(s.city for s in scenes).items())),
            checksums=checksums,
            checksum=combined_checksum(checksums),
            quarantine=tuple(bad),
            bytes=0,  # set with the sidecar: the shard's size includes it
            seconds=time.perf_counter() - t0,
        )
        sidecar = {"version_id": task.version_id, "files": list(task.rel_files)}
        result = _write_sidecar(tmp, sidecar, result)
        if final.exists():
            shutil.rmtree(final)
        os.rename(tmp, final)
        return result


def _write_sidecar(folder: Path, extra: dict[str, Any], result: ShardResult) -> ShardResult:
    """Write the sidecar, once, recording its shard's size as :func:`shard_bytes` measures it:
    the whole folder, the sidecar itself included. The sidecar's length depends on that number
    only through its digits, so the size is found in memory in two or three encodings."""
    data = shard_bytes(folder)  # everything but the sidecar, not written yet
    size = data
    while True:
        result = dataclasses.replace(result, bytes=size)
        payload = {**extra, **result.to_sidecar()}
        settled = data + len(atomic.json_bytes(payload))
        if settled == size:
            break
        size = settled
    atomic.write_json_atomic(folder / SHARD_INFO, payload)
    return result


def _tmp_name(task: ShardTask) -> str:
    """The shard's temporary folder in this process (a build removes stale ones first)."""
    return f".{task.name}.incomplete-{os.getpid()}"


@lru_cache(maxsize=1)
def worker_for(spec: WorkerSpec) -> ShardWorker:
    """This process's worker for ``spec`` (made on first use; one at a time, so that a process
    that builds another dataset lets the old maps go)."""
    return ShardWorker(get_format(spec.format).open_maps(spec.map_paths(), spec.max_points))


def run_task(spec: WorkerSpec, task: ShardTask) -> ShardResult:
    """Build ``task`` with this process's worker for ``spec`` (what a pool process runs)."""
    return worker_for(spec).build(task)


def finished_shard(task: ShardTask) -> ShardResult | None:
    """The result of an already complete, intact shard for exactly this task, else None."""
    final = Path(task.version_root) / task.rel_path
    try:
        side = json.loads((final / SHARD_INFO).read_text())
    except (OSError, json.JSONDecodeError):
        return None
    if not isinstance(side, dict):
        return None
    if side.get("version_id") != task.version_id or side.get("files") != list(task.rel_files):
        return None
    if shard_checksums(LocalStore(final), "") != side.get("checksums"):
        return None
    return ShardResult.from_sidecar(side)
