"""A cache of parsed city maps, so that a rerun or a small build does not re-parse a big XML.

Parsing an Argoverse vector map of ~10,000 lane segments costs seconds, paid by every process
that builds scenes of its city. The parsed :class:`LaneTable` is stored once per map *content*:
the entry's name is the SHA-256 of the map file's bytes (and the city and this cache's format
version), so an edited map is a new entry and a stale one can never be served. An entry is
``<key>.npz`` (the table's arrays, uncompressed) and ``<key>.json`` (the payload's SHA-256,
written last): both are written atomically, and a read verifies the payload against its recorded
checksum, as a shard is verified. An entry that fails to verify is ignored (and rewritten).

Where: ``$FTGN_MAP_CACHE`` (``off`` turns the cache off), else ``$XDG_CACHE_HOME/ftgn/maps``,
else ``~/.cache/ftgn/maps``. A cache folder that cannot be written is not an error: the map is
then parsed as before.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
import os
from collections.abc import Callable
from dataclasses import fields
from pathlib import Path

import numpy as np

from ftgn.atomic import write_json_atomic
from ftgn.pipeline.records import LaneTable

CACHE_ENV = "FTGN_MAP_CACHE"
"""Environment variable naming the map cache folder; ``off`` (or ``0``, empty) disables it."""
FORMAT_VERSION = 2
"""Bumped whenever the stored arrays or :class:`LaneTable` change meaning."""
_ARRAYS = tuple(f.name for f in fields(LaneTable) if f.name != "city")


def cache_dir() -> Path | None:
    """The map cache folder, or None when the cache is turned off."""
    value = os.environ.get(CACHE_ENV)
    if value is not None:
        return None if value.strip().lower() in ("", "0", "off", "false", "no") else Path(value)
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "ftgn" / "maps"


def entry_key(map_bytes: bytes, city: str) -> str:
    """The entry name for a map's bytes: content hash, city, cache format version."""
    digest = hashlib.sha256(map_bytes).hexdigest()
    return f"{digest}-{city}-v{FORMAT_VERSION}"


def _encode(table: LaneTable) -> bytes:
    """The table's arrays; an optional one that is None (a format without it) is left out."""
    buf = io.BytesIO()
    arrays = {name: getattr(table, name) for name in _ARRAYS}
    np.savez(buf, **{name: a for name, a in arrays.items() if a is not None})
    return buf.getvalue()


def _decode(payload: bytes, city: str) -> LaneTable:
    with np.load(io.BytesIO(payload), allow_pickle=False) as npz:
        return LaneTable(city=city, **{name: npz[name] for name in _ARRAYS if name in npz.files})


def read_entry(folder: Path, key: str, city: str) -> LaneTable | None:
    """The cached table of ``key``, or None when there is none or it does not verify."""
    try:
        meta = json.loads((folder / f"{key}.json").read_text())
        payload = (folder / f"{key}.npz").read_bytes()
    except (OSError, ValueError):
        return None
    if not isinstance(meta, dict) or meta.get("sha256") != hashlib.sha256(payload).hexdigest():
        return None
    try:
        return _decode(payload, city)
    except (OSError, ValueError, KeyError, TypeError):
        return None


def write_entry(folder: Path, key: str, table: LaneTable) -> None:
    """Store ``table`` under ``key``: the payload first, its checksum record last (atomic)."""
    payload = _encode(table)
    folder.mkdir(parents=True, exist_ok=True)
    tmp = folder / f".{key}.npz.tmp-{os.getpid()}"
    with open(tmp, "wb") as fh:
        fh.write(payload)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, folder / f"{key}.npz")
    record = {"sha256": hashlib.sha256(payload).hexdigest(), "city": table.city,
              "lanes": len(table), "version": FORMAT_VERSION}  # fmt: skip
    write_json_atomic(folder / f"{key}.json", record)


def cached_table(path: Path, city: str, parse: Callable[[Path, str], LaneTable]) -> LaneTable:
    """``parse(path, city)``, served from the map cache when the file's bytes were seen before.

    A parse error propagates (and nothing is cached); an unwritable cache is skipped.
    """
    folder = cache_dir()
    if folder is None:
        return parse(path, city)
    try:
        data = path.read_bytes()
    except OSError:
        return parse(path, city)  # the parser names the read error
    key = entry_key(data, city)
    hit = read_entry(folder, key, city)
    if hit is not None:
        return hit
    table = parse(path, city)
    # A read-only or full cache folder: parsing again next time is the only cost.
    with contextlib.suppress(OSError):
        write_entry(folder, key, table)
    return table
