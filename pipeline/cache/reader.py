"""Read a cache version: ``open_cache(path, split)`` → length, ``scene(i)``, shards.

A shard is checksummed against the manifest before it is decoded (by default), so a flipped byte
or a truncated chunk is refused with the shard and array named instead of being trained on. Nothing
in a cache is executed: the manifest is JSON and the shards are plain numeric Zarr arrays.
"""

from __future__ import annotations

import bisect
from collections import OrderedDict
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ftgn.errors import CacheError, CorruptShardError
from ftgn.pipeline.augment import AugmentParams
from ftgn.pipeline.cache import manifest as mf
from ftgn.pipeline.cache import storage
from ftgn.pipeline.cache.shard import SCHEMA_VERSION, ShardData, read_shard
from ftgn.pipeline.records import SceneRecord


@dataclass(frozen=True)
class ShardInfo:
    path: str
    first_scene: int
    num_scenes: int
    checksum: str
    arrays: dict[str, str]


def check_shard(root: storage.Root, info: ShardInfo) -> list[str]:
    """Problems of one shard against its manifest entry (empty when intact)."""
    if not storage.shard_exists(root, info.path):
        return [f"{info.path}: shard folder missing"]
    actual = storage.shard_checksums(root, info.path)
    problems = [
        f"{info.path}: array {name!r} checksum mismatch (content changed or truncated)"
        for name in sorted(info.arrays)
        if actual.get(name) != info.arrays[name]
    ]
    return problems


class CacheSplit:
    """One split of one cache version. Decoded shards are kept in a small LRU."""

    def __init__(
        self, version_root: storage.Root, manifest: dict[str, Any], split: str, *,
        verify: bool = True, max_cached_shards: int = 2,
    ) -> None:  # fmt: skip
        if manifest.get("shard_schema_version") != SCHEMA_VERSION:
            raise CacheError(
                f"shard schema version {manifest.get('shard_schema_version')!r}; this ftgn reads "
                f"version {SCHEMA_VERSION}",
                path=storage.join(version_root, mf.MANIFEST),
                field="shard_schema_version",
            )
        if split not in manifest["splits"]:
            raise CacheError(
                f"no split {split!r}; this version has {sorted(manifest['splits'])}",
                path=version_root,
            )
        self.root = version_root
        self.manifest = manifest
        self.split = split
        self.verify = verify
        self.shards = [
            ShardInfo(s["path"], s["first_scene"], s["num_scenes"], s["checksum"], s["arrays"])
            for s in manifest["splits"][split]["shards"]
        ]
        self._starts = [s.first_scene for s in self.shards]
        self._cache: OrderedDict[int, ShardData] = OrderedDict()
        self._max_cached = max_cached_shards

    @property
    def version_id(self) -> str:
        return str(self.manifest["version_id"])

    @property
    def num_variants(self) -> int:
        return int(self.manifest["config"]["augment"]["variants"])

    @property
    def num_shards(self) -> int:
        return len(self.shards)

    def __len__(self) -> int:
        return int(self.manifest["splits"][self.split]["scenes"])

    def read_shard(self, j: int) -> ShardData:
        """Decode shard ``j`` (verifying its checksums first unless ``verify=False``)."""
        if j in self._cache:
            self._cache.move_to_end(j)
            return self._cache[j]
        info = self.shards[j]
        if self.verify:
            problems = check_shard(self.root, info)
            if problems:
                raise CorruptShardError("; ".join(problems), path=self.root)
        data = read_shard(storage.join(self.root, info.path))
        if data.attrs.get("schema_version") != SCHEMA_VERSION:
            raise CorruptShardError(
                f"shard schema version {data.attrs.get('schema_version')!r}; expected "
                f"{SCHEMA_VERSION}",
                path=storage.join(self.root, info.path),
            )
        if len(data) != info.num_scenes:
            raise CorruptShardError(
                f"{len(data)} scenes; the manifest says {info.num_scenes}",
                path=storage.join(self.root, info.path),
            )
        self._cache[j] = data
        if len(self._cache) > self._max_cached:
            self._cache.popitem(last=False)
        return data

    def locate(self, i: int) -> tuple[int, int]:
        """Global scene index → (shard, index within the shard)."""
        if not 0 <= i < len(self):
            raise IndexError(f"scene {i} out of range 0..{len(self) - 1}")
        j = bisect.bisect_right(self._starts, i) - 1
        while self.shards[j].num_scenes == 0 or i - self._starts[j] >= self.shards[j].num_scenes:
            j += 1
        return j, i - self._starts[j]

    def scene(self, i: int) -> SceneRecord:
        j, k = self.locate(i)
        return self.read_shard(j).scene(k, self.split)

    def augmentation(self, i: int, variant: int) -> AugmentParams:
        if not 0 <= variant < self.num_variants:
            raise IndexError(f"variant {variant}; this cache has {self.num_variants}")
        j, k = self.locate(i)
        scale, offsets = self.read_shard(j).augmentation(k, variant)
        return AugmentParams(scale=scale, offsets=offsets)

    def index_of(self, scene_id: str) -> int:
        for j, info in enumerate(self.shards):
            ids = self.read_shard(j).scene_ids
            if scene_id in ids:
                return info.first_scene + ids.index(scene_id)
        raise KeyError(f"scene {scene_id!r} not in split {self.split!r}")

    def iter_shard(self, j: int):  # type: ignore[no-untyped-def]
        data = self.read_shard(j)
        for k in range(len(data)):
            yield data.scene(k, self.split)

    def __iter__(self):  # type: ignore[no-untyped-def]
        for j in range(self.num_shards):
            yield from self.iter_shard(j)


def open_cache(path: str | Path, split: str = "train", *, verify: bool = True) -> CacheSplit:
    """Open one split of a cache version (``path``: a version folder or a cache root)."""
    root, manifest = storage.open_version(path)
    return CacheSplit(root, manifest, split, verify=verify)


def open_manifest(path: str | Path) -> tuple[storage.Root, dict[str, Any]]:
    return storage.open_version(path)
