"""Make a version's scene index: at the end of a build, for an existing version
(``ftgn-prep index``), or in memory for a version that has none.

A version's rows come from its shards (one decode of the :data:`~.index.NEEDED` arrays per shard)
and its inputs: each scene's file (the shard's input list less the quarantined ones, in order)
and that file's content hash. At the end of a build the hashes are the plan's own, the ones the
version id was derived from; for an existing version (the manifest keeps only per-split digests)
they are taken again and checked against those digests, so they are proven to be the same inputs.
A view's rows are its sources' rows, renumbered (nothing is decoded).

The index file is written atomically under a dot-name that ``manifest.stale_temporaries`` finds,
before the manifest that records its sha256.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl

from ftgn import atomic
from ftgn.errors import CacheError
from ftgn.pipeline.cache.index import columns as ix
from ftgn.pipeline.cache.read.shard_sources import is_view, listed_shards, source_versions
from ftgn.pipeline.cache.store import manifest as mf
from ftgn.pipeline.cache.store.backends import LocalStore, Store, StoreLike, local_path
from ftgn.pipeline.cache.store.lock import BuildLock
from ftgn.pipeline.cache.store.shard_decode import read_columns
from ftgn.pipeline.cache.store.shard_layout import SHARD_INFO
from ftgn.pipeline.cache.store.version_id import hash_inputs, inputs_digest
from ftgn.pipeline.config import FRAME_RATE_HZ
from ftgn.pipeline.format_registry import get_format


@dataclass(frozen=True, kw_only=True)
class IndexedShard:
    """One shard of a version, as the index needs it."""

    split: str
    position: int
    """Its position in the split's shard list."""
    path: str
    files: tuple[str, ...] | None
    """Its input files (raw-root relative, in shard order, quarantined ones included); None
    when unknown."""


def dt_s(manifest: Mapping[str, Any]) -> float:
    return 1.0 / float(manifest["config"]["scene"].get("frame_rate_hz", FRAME_RATE_HZ))


def version_index(
    store: Store, shards: Sequence[IndexedShard], quarantine: Sequence[Mapping[str, str]], *,
    dt: float, hashes: Mapping[str, str] | None = None,
) -> pl.DataFrame:  # fmt: skip
    """The index of an ordinary version: each split's scenes in shard order, then its
    quarantined inputs."""
    parts = []
    for split in sorted({s.split for s in shards} | {q["split"] for q in quarantine}):
        bad = {q["file"] for q in quarantine if q["split"] == split}
        for shard in sorted((s for s in shards if s.split == split), key=lambda s: s.position):
            cols, _ = read_columns(store, shard.path, ix.NEEDED)
            files = None
            if shard.files is not None:
                files = [f for f in shard.files if f not in bad]
                if len(files) != int(cols["scene_num_agents"].shape[0]):
                    raise CacheError(
                        f"the shard's input list less its quarantined files has {len(files)} "
                        f"files for {cols['scene_num_agents'].shape[0]} scenes",
                        path=store.where(shard.path),
                    )
            parts.append(ix.scene_rows(cols, split=split, shard=shard.position, dt_s=dt,
                                       source_files=files, hashes=hashes))  # fmt: skip
        parts.append(ix.quarantine_rows(split, quarantine, hashes))
    return ix.concat(parts)


def input_hashes(
    raw: Path, format_name: str, inputs: Mapping[str, Sequence[str]],
    digests: Mapping[str, str], workers: int = 1,
) -> dict[str, str]:  # fmt: skip
    """Input (raw-relative path) → its content hash (``source_sha256``), for ``inputs`` (split →
    that split's inputs), checked against the manifest's split ``digests``."""
    fmt = get_format(format_name)
    parts = {rel: [p.relative_to(raw).as_posix() for p in fmt.input_files(raw / rel)]
             for rels in inputs.values() for rel in rels}  # fmt: skip
    files = sorted({f for fs in parts.values() for f in fs})
    missing = [f for f in files if not (raw / f).is_file()]
    if missing:
        raise CacheError(f"{len(missing)} inputs of this version are missing under {raw} "
                         f"(first {missing[0]!r})", path=raw)  # fmt: skip
    file_hash = dict(zip(files, hash_inputs([raw / f for f in files], workers), strict=True))
    for split, rels in inputs.items():
        got = inputs_digest({f: file_hash[f] for rel in rels for f in parts[rel]})
        if got != digests.get(split):
            raise CacheError(
                f"the inputs of split {split!r} under {raw} are not the ones this version was "
                "built from (their digest differs from the manifest's; changed since?)",
                path=raw,
            )
    return {rel: file_hash[fs[0]] if len(fs) == 1 else inputs_digest({f: file_hash[f] for f in fs})
            for rel, fs in parts.items()}  # fmt: skip


def view_index(version: Store, manifest: Mapping[str, Any]) -> pl.DataFrame:
    """A view's index from its sources' indexes: the rows its shard entries select, renumbered."""
    sources = source_versions(version, manifest)
    tables = {name: index_table(store, m) for name, (store, m) in sources.items()}
    shards = {name: listed_shards(m) for name, (_, m) in sources.items()}
    parts = []
    for split in sorted(manifest["splits"]):
        for j, e in enumerate(manifest["splits"][split]["shards"]):
            src_split, pos, _ = shards[e["source"]][e["path"]]
            rows = ix.scenes_of(tables[e["source"]], src_split).filter(pl.col("shard") == pos)
            if e.get("rows") is not None:
                rows = rows[np.asarray(e["rows"], np.int64)]
            parts.append(rows.with_columns(
                split=pl.lit(split), shard=pl.lit(j, pl.Int32),
                row=pl.int_range(rows.height, dtype=pl.Int32),
            ))  # fmt: skip
    return ix.concat(parts)


def scene_index(where: StoreLike) -> pl.DataFrame:
    """The scene index of a cache root (its LATEST version), a version or a view; a path, URL or
    store (see :func:`index_table`)."""
    version = mf.find_version(where)
    return index_table(version, mf.read_manifest(version))


def index_table(version: Store, manifest: Mapping[str, Any]) -> pl.DataFrame:
    """The version's index: its file when the manifest lists one, else computed in memory (from
    the shards and their sidecars, without input hashes; a view from its sources)."""
    table = ix.read_index(version, manifest)
    if table is not None:
        return table
    if is_view(manifest):
        return view_index(version, manifest)
    return version_index(version, existing_shards(version, manifest), manifest["quarantine"],
                         dt=dt_s(manifest))  # fmt: skip


def existing_shards(version: Store, manifest: Mapping[str, Any]) -> list[IndexedShard]:
    """The shards of a written version, their input lists from their sidecars."""
    out = []
    for split, info in manifest["splits"].items():
        for j, s in enumerate(info["shards"]):
            try:
                side = json.loads(version.read_bytes(f"{s['path']}/{SHARD_INFO}"))
                files = tuple(side["files"]) if isinstance(side, dict) else None
            except (OSError, ValueError, KeyError, TypeError):
                files = None  # no readable sidecar: the scene's file is unknown
            out.append(IndexedShard(split=split, position=j, path=s["path"], files=files))
    return out


def write_index(version_root: Path, table: pl.DataFrame) -> dict[str, Any]:
    """Write ``table`` as the version's index file, atomically; the manifest's entry for it."""
    blob = ix.index_bytes(table)
    final = version_root / ix.INDEX_FILE
    tmp = final.with_name(f".{final.name}.tmp-{os.getpid()}")
    try:
        with open(tmp, "wb") as fh:
            fh.write(blob)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, final)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise CacheError(f"cannot write the scene index ({exc.strerror or exc}); free space, then "
                         "rerun", path=final) from exc  # fmt: skip
    return ix.index_entry(blob, table.height)


@dataclass(frozen=True, kw_only=True)
class IndexReport:
    version: Path
    rows: int
    scenes: int
    hashed: bool
    """Whether the rows carry their inputs' hashes."""
    up_to_date: bool


def ensure_index(where: str | Path, *, raw: Path | None = None, workers: int = 1) -> IndexReport:
    """Give an existing version (or view) its index file, unless it has an intact one; with
    ``raw``, (re)build it with the hashes of the raw inputs, checked against the manifest."""
    version = mf.find_version(LocalStore(local_path(where)))
    root = Path(version.location)
    manifest = mf.read_manifest(version)
    if raw is None:
        try:
            table = ix.read_index(version, manifest)
        except CacheError:
            table = None  # damaged: rebuilt below
        if table is not None:
            return _report(root, table, up_to_date=True)
    if is_view(manifest):
        if raw is not None:
            raise CacheError(
                "a view's index is made from its sources' indexes; index the source versions "
                "with --raw, then remake the view",
                path=root,
            )
        table = view_index(version, manifest)
    else:
        hashes = None
        if raw is not None:
            shards = existing_shards(version, manifest)
            if any(s.files is None for s in shards):
                raise CacheError("a shard has no readable sidecar (shard.json); its inputs are "
                                 "unknown", path=root)  # fmt: skip
            inputs = {s: [f for sh in shards if sh.split == s for f in sh.files or ()]
                      for s in manifest["splits"]}  # fmt: skip
            digests = {s: d["digest"] for s, d in manifest["inputs"]["splits"].items()}
            hashes = input_hashes(Path(raw).resolve(), manifest.get("format", "av1"), inputs,
                                  digests, workers)  # fmt: skip
        table = version_index(LocalStore(root), existing_shards(version, manifest),
                              manifest["quarantine"], dt=dt_s(manifest), hashes=hashes)  # fmt: skip
    with BuildLock(root):
        entry = write_index(root, table)
        try:
            current = mf.read_manifest(version)  # as it is now that the lock is held
            atomic.write_json_atomic(root / mf.MANIFEST, {**current, "index": entry})
        except OSError as exc:
            raise CacheError(f"cannot write the manifest ({exc.strerror or exc})",
                             path=root / mf.MANIFEST) from exc  # fmt: skip
    return _report(root, table, up_to_date=False)


def _report(root: Path, table: pl.DataFrame, *, up_to_date: bool) -> IndexReport:
    scenes = ix.scenes_of(table)
    return IndexReport(version=root, rows=table.height, scenes=scenes.height,
                       hashed=scenes.height > 0 and scenes["source_sha256"].null_count() == 0,
                       up_to_date=up_to_date)  # fmt: skip


def intact_index(version_root: Path) -> dict[str, Any] | None:
    """The ``index`` entry of the version's manifest if its file is intact, else None (a rerun
    of a finished build keeps it: the same version id means the same inputs and shards)."""
    store = LocalStore(version_root)
    try:
        manifest = mf.read_manifest(store)
        if ix.read_index(store, manifest) is None:
            return None
    except CacheError:
        return None
    entry: dict[str, Any] = manifest["index"]
    return entry


def build_index(
    version_root: Path, raw: Path, format_name: str, tasks: Sequence[Any], results: Sequence[Any],
    base: Mapping[str, Any], workers: int, source_hashes: Mapping[str, str] | None = None,
) -> dict[str, Any]:  # fmt: skip
    """At the end of a build: index the shards just written and write the file; the manifest's
    ``index`` entry. ``source_hashes`` are the plan's (taken while planning, so the inputs are not
    read twice); without them the inputs are hashed again and checked against the digests."""
    inputs: dict[str, list[str]] = {}
    for t in sorted(tasks, key=lambda t: (t.split, t.index)):
        inputs.setdefault(t.split, []).extend(t.rel_files)
    if source_hashes is not None and all(r in source_hashes for rs in inputs.values() for r in rs):
        hashes = dict(source_hashes)
    else:
        digests = {s: d["digest"] for s, d in base["inputs"]["splits"].items()}
        hashes = input_hashes(raw, format_name, inputs, digests, workers)
    files = {(t.split, t.index): tuple(t.rel_files) for t in tasks}
    shards = [IndexedShard(split=r.split, position=r.index, path=r.path,
                           files=files.get((r.split, r.index))) for r in results]  # fmt: skip
    quarantine = [q for r in results for q in r.quarantine]
    store = LocalStore(version_root)
    table = version_index(store, shards, quarantine, dt=dt_s(base), hashes=hashes)
    return write_index(version_root, table)
