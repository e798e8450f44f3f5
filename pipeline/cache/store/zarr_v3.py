"""A Zarr v3 group of one-chunk arrays, written and read without zarr: the one seam between the
shard layout and the bytes on disk.

:func:`write_group` writes the files zarr 3 writes for the same arrays, byte for byte (a test
writes both), without zarr: its import (0.26-0.4 s) and ~6 ms of Python per array were ~0.5 s of
a 3.8 s 1,000-scene dense build. :func:`decode_group` reads such a group back with blosc alone
(the same values as zarr, without its ~5 ms of Python per array) and returns None for any other
layout, so that the caller falls back to zarr, which names what is wrong.
"""

from __future__ import annotations

import json
import threading
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
from numcodecs import Blosc, blosc


def array_metadata(data: np.ndarray, level: int) -> dict[str, Any]:
    """The ``zarr.json`` zarr 3 writes for ``data`` as one chunk of C-order little-endian bytes
    compressed by blosc (zstd at ``level``, byte shuffle: it groups the exponent bytes of floats
    and the high bytes of ints together); a test holds it to zarr's own, byte for byte."""
    return {
        "shape": list(data.shape),
        "data_type": data.dtype.name,
        "chunk_grid": {"name": "regular", "configuration": {
            "chunk_shape": [max(1, n) for n in data.shape]}},
        "chunk_key_encoding": {"name": "default", "configuration": {"separator": "/"}},
        "fill_value": 0.0 if data.dtype.kind == "f" else 0,
        "codecs": [
            # zarr names no byte order for 1-byte types
            {"name": "bytes", **({"configuration": {"endian": "little"}}
                                 if data.dtype.itemsize > 1 else {})},
            {"name": "blosc", "configuration": {
                "typesize": data.dtype.itemsize, "cname": "zstd", "clevel": level,
                "shuffle": "shuffle", "blocksize": 0}},
        ],
        "attributes": {},
        "zarr_format": 3,
        "node_type": "array",
        "storage_transformers": [],
    }  # fmt: skip


def chunk_key(name: str, ndim: int) -> str:
    """The file of array ``name``'s one chunk, relative to the shard (zarr 3's default key
    encoding: ``c/0`` for a 1-D array, ``c/0/0`` for a 2-D one, ...)."""
    return f"{name}/c/" + "/".join(["0"] * max(ndim, 1))


def _metadata_bytes(meta: Mapping[str, Any]) -> bytes:
    return json.dumps(meta, indent=2, allow_nan=True).encode()  # zarr 3's encoding of zarr.json


def write_group(
    path: Path, arrays: Mapping[str, np.ndarray], attrs: Mapping[str, Any], level: int
) -> None:
    """Write each array (little-endian, C order: the caller casts) as one chunk of a new
    Zarr v3 group at ``path`` (a fresh folder), compressed by blosc zstd at ``level``."""
    path.mkdir(parents=True, exist_ok=False)
    group = {"attributes": dict(attrs), "zarr_format": 3, "node_type": "group"}
    (path / "zarr.json").write_bytes(_metadata_bytes(group))
    for name, data in arrays.items():
        folder = path / name
        folder.mkdir()
        (folder / "zarr.json").write_bytes(_metadata_bytes(array_metadata(data, level)))
        if data.size:  # zarr writes no chunk for an empty array
            chunk = path / chunk_key(name, data.ndim)
            chunk.parent.mkdir(parents=True)
            chunk.write_bytes(_compress(data, level))


_BLOSC_SETTING = threading.Lock()


@contextmanager
def blosc_in_this_thread() -> Iterator[None]:
    """Blosc without threads of its own, as zarr calls it: blosc's threads place a compressed
    chunk's blocks in the order they finish (other bytes on each run), and a loader worker, a
    process for a core, has no core to give them. zarr's import turns them off for the whole
    process; here the switch is the caller's and put back after (under a lock: it is a global)."""
    with _BLOSC_SETTING:
        threads = blosc.use_threads
        blosc.use_threads = False
        try:
            yield
        finally:
            blosc.use_threads = threads


def _compress(data: np.ndarray, level: int) -> bytes:
    """``data``'s bytes as one blosc chunk (zstd at ``level``, byte shuffle), as zarr makes it."""
    codec = Blosc(cname="zstd", clevel=level, shuffle=Blosc.SHUFFLE, blocksize=0,
                  typesize=data.dtype.itemsize)  # fmt: skip
    with blosc_in_this_thread():
        return bytes(codec.encode(data.reshape(-1).view(np.uint8)))


def _one_chunk_shape(meta: Mapping[str, Any], dtype: np.dtype) -> tuple[int, ...] | None:
    """The shape of an array whose metadata is what :func:`write_group` writes (one chunk,
    C order, little-endian bytes then blosc), or None for any other layout."""
    shape = tuple(int(n) for n in meta.get("shape", ()))
    codecs = meta.get("codecs") or [{}]
    if (
        meta.get("zarr_format") != 3
        or meta.get("node_type") != "array"
        or meta.get("data_type") != dtype.name
        or meta.get("storage_transformers", [])
        or meta.get("chunk_grid") != {"name": "regular", "configuration": {
            "chunk_shape": [max(1, n) for n in shape]}}
        or meta.get("chunk_key_encoding") != {"name": "default", "configuration": {
            "separator": "/"}}
        or [c.get("name") for c in codecs] != ["bytes", "blosc"]
        or codecs[0].get("configuration", {}).get("endian", "little") != "little"
    ):  # fmt: skip
        return None
    return shape


def _blosc_sizes(chunk: bytes) -> tuple[int, int] | None:
    """(uncompressed, compressed) sizes from a blosc chunk's 16-byte header (bytes 4-7 and
    12-15, little-endian), or None when it is too short to have one."""
    if len(chunk) < 16:
        return None
    return int.from_bytes(chunk[4:8], "little"), int.from_bytes(chunk[12:16], "little")


def decode_group(
    files: Mapping[str, bytes], dtypes: Mapping[str, np.dtype]
) -> tuple[dict[str, np.ndarray], dict[str, Any]] | None:
    """(arrays, attributes) from a group's file bytes (paths relative to the group), each array
    ``name`` of ``dtypes`` decoded with blosc directly; None when any array is not laid out as
    :func:`write_group` writes it or does not decode to its size."""
    try:
        attrs = dict(json.loads(files["zarr.json"])["attributes"])
        columns: dict[str, np.ndarray] = {}
        for name, dtype in dtypes.items():
            shape = _one_chunk_shape(json.loads(files[f"{name}/zarr.json"]), dtype)
            if shape is None:
                return None
            out = np.empty(shape, dtype)
            if out.size:
                chunk = files.get(chunk_key(name, len(shape)))
                if chunk is None or _blosc_sizes(chunk) != (out.nbytes, len(chunk)):
                    return None  # blosc would fill a larger buffer in part, without a word
                with blosc_in_this_thread():
                    Blosc().decode(chunk, out=out)
            columns[name] = out
    except (KeyError, TypeError, ValueError, RuntimeError):  # damaged bytes: the general path
        return None
    return columns, attrs
