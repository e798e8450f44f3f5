"""The shard writer writes the files zarr 3 writes, byte for byte, without zarr.

``write_shard`` makes a shard's Zarr v3 metadata and blosc chunks itself (zarr's import and
per-array Python were ~0.5 s of a 3.8 s build of 1,000 dense scenes); zarr's own writer, called
here the way the writer called it before, is the reference: same file names, same bytes, for
real shards, an empty one and one 64x larger, at compression levels 1, 5 and 9.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, cast

import numpy as np
import pytest
import zarr
from numcodecs import blosc
from zarr.codecs import BloscCodec

from ftgn.pipeline.cache.builder.driver import build_cache
from ftgn.pipeline.cache.store.backends import LocalStore
from ftgn.pipeline.cache.store.shard_decode import decode_arrays, read_shard
from ftgn.pipeline.cache.store.shard_layout import ARRAYS, write_shard
from ftgn.pipeline.config import AugmentConfig, CacheConfig


def zarr_write(
    path: Path, columns: dict[str, np.ndarray], attrs: dict[str, Any], level: int
) -> None:
    """The reference: zarr 3 writing each column as one chunk (bytes + blosc zstd, shuffle)."""
    group = zarr.open_group(str(path), mode="w", zarr_format=3, attributes=attrs)
    for name in ARRAYS:
        data = np.ascontiguousarray(columns[name], dtype=ARRAYS[name]["dtype"])
        codec = BloscCodec(
            cname="zstd", clevel=level, shuffle="shuffle", typesize=data.dtype.itemsize
        )
        arr = group.create_array(
            name, shape=data.shape, dtype=data.dtype, chunks=tuple(max(1, n) for n in data.shape),
            compressors=[codec], fill_value=0, config={"write_empty_chunks": True},
        )  # fmt: skip
        if data.size:
            arr[...] = data


def tree(path: Path) -> dict[str, bytes]:
    return {
        p.relative_to(path).as_posix(): p.read_bytes()
        for p in sorted(path.rglob("*"))
        if p.is_file()
    }


@pytest.fixture(scope="module")
def shard_columns(
    synth_raw: Path, tmp_path_factory: pytest.TempPathFactory
) -> list[tuple[dict[str, np.ndarray], dict[str, Any]]]:
    """The columns of every shard of a small synthetic cache with 2 augmentation variants."""
    root = tmp_path_factory.mktemp("writer") / "cache"
    cfg = CacheConfig(scenes_per_shard=16, augment=AugmentConfig(variants=2))
    build_cache(
        synth_raw, synth_raw / "map_files", root, splits=["train", "val"], workers=1, config=cfg
    )
    shards = sorted(root.glob("v-*/*/shard-*.zarr"))
    assert shards, "the fixture cache has shards"
    out = []
    for shard in shards:
        decoded = decode_arrays(LocalStore(shard))
        assert decoded.problems == ()
        out.append((decoded.columns, decoded.attrs))
    return out


def random_like(rng: np.random.Generator, like: np.ndarray, times: int) -> np.ndarray:
    """Random values of ``like``'s dtype and inner shape, ``times`` as many rows."""
    shape = (like.shape[0] * times, *like.shape[1:])
    return (rng.random(shape) * 100).astype(like.dtype)


def test_big_chunks_are_the_same_bytes_every_time(
    shard_columns: list[tuple[dict[str, np.ndarray], dict[str, Any]]],
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """Blosc's threads would place a chunk's blocks in the order they finish (a different file
    each run); the writer compresses in one thread, so the same columns give the same bytes.
    numcodecs' default (``use_threads = None``: threads from the main thread) is restored here,
    since importing zarr, as this module does, turns them off for the whole process."""
    monkeypatch.setattr(blosc, "use_threads", None)
    columns, attrs = shard_columns[0]
    rng = np.random.default_rng(0)
    big = {k: random_like(rng, v, 64) for k, v in columns.items()}  # many blosc blocks a chunk
    assert big["lane_xy"].nbytes > 2**20
    for k in range(3):
        write_shard(tmp_path / f"s{k}", big, attrs, 5)
    assert tree(tmp_path / "s0") == tree(tmp_path / "s1") == tree(tmp_path / "s2")
    assert blosc.use_threads is None  # the process's setting, as it was


def empty_columns(like: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Every array empty with its inner shape (a shard whose files were all quarantined)."""
    return {k: v[:0] for k, v in like.items()}


@pytest.mark.parametrize("level", [1, 5, 9])
def test_the_files_are_zarrs_byte_for_byte(
    shard_columns: list[tuple[dict[str, np.ndarray], dict[str, Any]]], tmp_path: Path, level: int
) -> None:
    columns, attrs = shard_columns[0]
    big = {k: np.concatenate([v] * 64) for k, v in columns.items()}  # chunks of many blosc blocks
    cases = [*shard_columns, (empty_columns(columns), attrs), (big, attrs)]
    compared: set[str] = set()
    for k, (columns, attrs) in enumerate(cases):
        ours, theirs = tmp_path / f"ours-{k}", tmp_path / f"zarr-{k}"
        write_shard(ours, columns, attrs, level)
        zarr_write(theirs, columns, attrs, level)
        got, want = tree(ours), tree(theirs)
        assert sorted(got) == sorted(want)
        for name in want:
            assert got[name] == want[name], name
        compared |= set(got)
    assert "aug_offset/c/0/0/0" in compared, "a 3-D array (aug_offset) was compared"


def test_zarr_reads_what_it_wrote(
    shard_columns: list[tuple[dict[str, np.ndarray], dict[str, Any]]], tmp_path: Path
) -> None:
    columns, attrs = shard_columns[0]
    write_shard(tmp_path / "s", columns, attrs, 5)
    group = zarr.open_group(str(tmp_path / "s"), mode="r", zarr_format=3)
    assert dict(group.attrs) == attrs
    for name in ARRAYS:
        got = np.asarray(cast("zarr.Array[Any]", group[name])[...])  # an array, not a subgroup
        assert got.dtype == np.dtype(ARRAYS[name]["dtype"]) and np.array_equal(
            got, columns[name]
        ), name
    assert len(read_shard(LocalStore(tmp_path / "s"))) > 0  # and the direct reader


def test_refuses_an_existing_folder(
    shard_columns: list[tuple[dict[str, np.ndarray], dict[str, Any]]], tmp_path: Path
) -> None:
    """The worker writes into a fresh temporary folder; a leftover one is its to remove."""
    (tmp_path / "s").mkdir()
    with pytest.raises(FileExistsError):
        write_shard(tmp_path / "s", *shard_columns[0], 5)
