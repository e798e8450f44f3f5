"""Read a cache version or view: ``open_cache(path, split)`` → length, ``scene(i)``, shards.

A shard is checksummed against the manifest before it is decoded (by default), so a flipped byte or
a truncated chunk is refused with the shard and array named instead of being trained on. Nothing in
a cache is executed: the manifest is JSON and the shards are plain numeric Zarr arrays. A view reads
its sources' shards and keeps its selected rows (``read/shard_sources.py``); to everything above the
reader it is a version like any other.
"""

from __future__ import annotations

import bisect
from collections import OrderedDict
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from ftgn.errors import CacheError, ConfigError, CorruptShardError
from ftgn.pipeline.augment import AugmentParams
from ftgn.pipeline.cache.read.shard_sources import restrict_shard, shard_sources
from ftgn.pipeline.cache.store import manifest as mf
from ftgn.pipeline.cache.store.backends import Store, StoreLike, as_store
from ftgn.pipeline.cache.store.checksum import check_shard, shard_files
from ftgn.pipeline.cache.store.shard_decode import ShardData, decode_files, read_shard, shard_data
from ftgn.pipeline.cache.store.shard_layout import SCHEMA_VERSION
from ftgn.pipeline.config import CacheConfig, from_dict
from ftgn.pipeline.records import SceneRecord


class CacheSplit:
    """One split of one cache version. Decoded shards are kept in a small LRU."""

    def __init__(
        self, version: StoreLike, manifest: dict[str, Any], split: str, *,
        verify: bool = True, max_cached_shards: int = 2,
    ) -> None:  # fmt: skip
        store = as_store(version)
        if manifest.get("shard_schema_version") != SCHEMA_VERSION:
            raise CacheError(
                f"shard schema version {manifest.get('shard_schema_version')!r}; this ftgn reads "
                f"version {SCHEMA_VERSION}: rebuild the cache from its raw data with "
                "ftgn-prep build-cache",
                path=store.where(mf.MANIFEST),
                field="shard_schema_version",
            )
        if split not in manifest["splits"]:
            raise CacheError(
                f"no split {split!r}; this version has {sorted(manifest['splits'])}",
                path=store.where(),
            )
        self.store = store
        self.root: Path | str = store.location
        """The version folder: a ``Path``, or the URL of a remote version."""
        self.manifest = manifest
        self.config = manifest_config(manifest, store)
        """The config the version was built with (scene steps, augmentation, format), typed."""
        self.split = split
        self.verify = verify
        self.shards = mf.shard_entries(manifest, split)
        self.sources = shard_sources(store, manifest, split)
        """Where each shard is read from: this folder, or a view's source version and rows."""
        self._starts = [s.first_scene for s in self.shards]
        self._cache: OrderedDict[int, ShardData] = OrderedDict()
        self._max_cached = max_cached_shards

    @property
    def version_id(self) -> str:
        """The full id of the dataset version (or view) the split belongs to."""
        return str(self.manifest["version_id"])

    @property
    def num_variants(self) -> int:
        """Augmentation variants cached per scene (0: none)."""
        return self.config.augment.variants

    @property
    def num_shards(self) -> int:
        """Shards of the split."""
        return len(self.shards)

    def __len__(self) -> int:
        return int(self.manifest["splits"][self.split]["scenes"])

    def read_shard(self, j: int) -> ShardData:
        """Decode shard ``j`` (verifying its checksums first unless ``verify=False``)."""
        if j in self._cache:
            self._cache.move_to_end(j)
            return self._cache[j]
        info, source = self.shards[j], self.sources[j]
        files = shard_files(source.store, info.path)
        if self.verify:
            problems = check_shard(source.store, info.path, info.arrays, files)
            if problems:
                raise CorruptShardError("; ".join(problems), path=source.store.where())
        decoded = decode_files(files)
        data = read_shard(source.store, info.path) if decoded is None else shard_data(*decoded)
        if data.attrs.get("schema_version") != SCHEMA_VERSION:
            raise CorruptShardError(
                f"shard schema version {data.attrs.get('schema_version')!r}; expected "
                f"{SCHEMA_VERSION}",
                path=source.store.where(info.path),
            )
        if len(data) != source.scenes:
            raise CorruptShardError(
                f"{len(data)} scenes; the manifest says {source.scenes}",
                path=source.store.where(info.path),
            )
        if source.rows is not None:
            data = restrict_shard(data, source.rows)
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
        """Scene ``i`` of the split (0-based, in shard order)."""
        j, k = self.locate(i)
        return self.read_shard(j).scene(k, self.split)

    def augmentation(self, i: int, variant: int) -> AugmentParams:
        """The cached augmentation ``variant`` of scene ``i``: scale and per-node offsets."""
        if not 0 <= variant < self.num_variants:
            raise IndexError(f"variant {variant}; this cache has {self.num_variants}")
        j, k = self.locate(i)
        scale, offsets = self.read_shard(j).augmentation(k, variant)
        return AugmentParams(scale=scale, offsets=offsets)

    def index_of(self, scene_id: str) -> int:
        """The index of the scene with id ``scene_id`` (a DataError naming it when absent)."""
        for j, info in enumerate(self.shards):
            ids = self.read_shard(j).scene_ids
            if scene_id in ids:
                return info.first_scene + ids.index(scene_id)
        raise KeyError(f"scene {scene_id!r} not in split {self.split!r}")

    def iter_shard(self, j: int) -> Iterator[SceneRecord]:
        """Every scene of shard ``j``, decoded once."""
        data = self.read_shard(j)
        for k in range(len(data)):
            yield data.scene(k, self.split)

    def __iter__(self) -> Iterator[SceneRecord]:
        for j in range(self.num_shards):
            yield from self.iter_shard(j)


def manifest_config(manifest: dict[str, Any], store: Store) -> CacheConfig:
    """The manifest's ``config`` as a :class:`CacheConfig`; a :class:`CacheError` naming the
    manifest when it is not one."""
    raw = manifest.get("config")
    try:
        if not isinstance(raw, dict):
            raise ConfigError(f"expected an object of CacheConfig fields, got {type(raw).__name__}")
        return from_dict(CacheConfig, raw)
    except ConfigError as exc:
        raise CacheError(
            f"config is not a CacheConfig ({exc})", path=store.where(mf.MANIFEST), field="config"
        ) from None


def open_manifest(where: StoreLike) -> tuple[Store, dict[str, Any]]:
    """(version store, validated manifest) of a version folder or cache root, local or remote."""
    version = mf.find_version(where)
    return version, mf.read_manifest(version)


def open_cache(where: StoreLike, split: str = "train", *, verify: bool = True) -> CacheSplit:
    """Open one split of a cache version (``where``: a version folder or a cache root, as a path,
    a URL or a store)."""
    version, manifest = open_manifest(where)
    return CacheSplit(version, manifest, split, verify=verify)
