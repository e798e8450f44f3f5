"""Shard checksums: one sha256 per array (its metadata and chunk files) and one of the group.

The checksum is defined over file *names and bytes*, not over a filesystem, so a shard built on
disk and copied to an object store checksums the same through any :class:`Store`. The manifest
records every array's checksum and their combination; a reader refuses a shard whose files differ.
"""

from __future__ import annotations

import hashlib
from collections.abc import Mapping
from pathlib import PurePosixPath

from ftgn.pipeline.cache.store.backends import Store
from ftgn.pipeline.cache.store.shard_layout import ARRAYS

GROUP_KEY = "zarr.json"
"""The group metadata (attributes: schema, version id, split) has a checksum of its own."""


def _array_of(name: str) -> str | None:
    """The checksum key a shard file belongs to (``None``: not checksummed, e.g. the sidecar)."""
    head = name.split("/", 1)[0]
    if name == GROUP_KEY:
        return GROUP_KEY
    return head if head in ARRAYS and "/" in name else None


def array_checksums(files: Mapping[str, bytes]) -> dict[str, str]:
    """sha256 of each array's files and of the group metadata, from (path relative to the shard →
    bytes); files are hashed in path order, each as its name, a NUL, then its bytes. A missing
    array hashes as empty, so a deleted folder is named like a damaged one."""
    hashes = {key: hashlib.sha256() for key in [*sorted(ARRAYS), GROUP_KEY]}
    for name in sorted(files, key=lambda n: PurePosixPath(n).parts):
        key = _array_of(name)
        if key is not None:
            hashes[key].update(name.encode() + b"\0")
            hashes[key].update(files[name])
    return {key: h.hexdigest() for key, h in hashes.items()}


def shard_files(store: Store, rel: str) -> dict[str, bytes]:
    """The checksummed files of the shard at ``rel`` (paths relative to it) → their bytes: one
    read serves both the checksums and the decoding (:func:`~.shard_decode.decode_files`), so
    what is decoded is what was checked."""
    names = [n for n in store.files(rel) if _array_of(n) is not None]
    return store.read_many(rel, names)


def shard_checksums(store: Store, rel: str) -> dict[str, str]:
    """:func:`array_checksums` of the shard at ``rel`` of ``store``."""
    return array_checksums(shard_files(store, rel))


def combined_checksum(checksums: Mapping[str, str]) -> str:
    """One digest of every array's checksum (the manifest's ``checksum`` of a shard)."""
    h = hashlib.sha256()
    for name in sorted(checksums):
        h.update(f"{name}={checksums[name]}\n".encode())
    return h.hexdigest()


def check_shard(
    store: Store, rel: str, recorded: Mapping[str, str],
    files: Mapping[str, bytes] | None = None,
) -> list[str]:  # fmt: skip
    """Problems of the shard at ``rel`` against the array checksums the manifest ``recorded``
    for it, one line per array (empty when intact); ``files``: its :func:`shard_files`, if read."""
    if not store.is_dir(rel):
        return [f"{rel}: shard folder missing"]
    actual = array_checksums(shard_files(store, rel) if files is None else files)
    return [
        f"{rel}: array {name!r} checksum mismatch (content changed or truncated)"
        for name in sorted(recorded)
        if actual.get(name) != recorded[name]
    ]
