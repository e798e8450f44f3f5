"""Views: new dataset versions that select scenes of existing ones, without copying a shard.

A view is a folder ``ROOT/<name>/`` beside the versions of a cache root, holding two files: its
manifest (layout version 2, ``schemas/derived/view_manifest_v2.json``) and its scene index. Each
shard entry of the manifest names a *source* (an ordinary version of the same root), a shard path in
it and the rows it selects; the reader decodes that shard once and slices the rows out
(``read/shard_sources.py``). A view of a view points straight at the original versions' shards, so
reading never goes through a chain; its manifest still records its parents, for lineage. What a view
selects is ``views/spec.py``; this module writes it.

A selection (:class:`ViewSpec`) runs over the parents' scene indexes, in a fixed order:

1. the parents' splits, same names concatenated in parent order (parents: one config, code and
   shard schema: versions built from different raw folders merge);
2. ``splits``: keep only these; 3. ``merge`` … ``merge_as``: these splits become one, in the
   order given (the leaderboard's train + val);
4. ``where``: a polars SQL condition over the index columns (``city = 'PIT' AND
   agent_speed_mps > 5``); 5. ``sample_fraction`` with ``sample_seed``: scene ``s`` stays when
   :func:`sample_value` (a hash of the seed and its id) is below the fraction, so the sample is
   the same for everyone, independent of row order and parents, and a smaller fraction with the
   same seed is a subset of a larger one; 6. ``first``: the first N scenes of each split.

Scene order stays the parents' (split by split), so a view's stream is a pure function of the
view, as a version's is. The view id hashes the parents' ids, the spec, and the index's schema
version and definitions (what ``where`` and "turns" mean); the name is only the folder.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import time
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ftgn import atomic
from ftgn.errors import CacheError, ConfigError
from ftgn.pipeline.cache.index import columns as ix
from ftgn.pipeline.cache.read.shard_sources import is_view, source_versions
from ftgn.pipeline.cache.store import manifest as mf
from ftgn.pipeline.cache.store.backends import LocalStore, Store, StoreLike, local_path
from ftgn.pipeline.cache.views.spec import (
    NAME,
    ViewSpec,
    parent_rows,
    sample_value,
    select,
    shard_entries,
)

__all__ = ["COMPATIBLE", "ViewReport", "ViewSpec", "make_view", "sample_value", "view_id"]

COMPATIBLE = ("format", "config", "code_version", "shard_schema_version")
"""What every parent of one view shares."""


def view_id(parent_ids: Sequence[str], spec: ViewSpec) -> str:
    """sha256 of the canonical JSON of the parents' ids, the spec and the index definitions."""
    payload = {"parents": list(parent_ids), "spec": spec.to_dict(),
               "index": {"version": ix.INDEX_VERSION, "definitions": ix.DEFINITIONS}}  # fmt: skip
    text = json.dumps(payload, sort_keys=True, separators=(",", ":"))  # canonical JSON
    return hashlib.sha256(text.encode()).hexdigest()


@dataclass(frozen=True, kw_only=True)
class ViewReport:
    name: str
    path: Path
    version_id: str
    splits: dict[str, int]
    """Scenes per split."""
    bytes_written: int
    seconds: float
    up_to_date: bool = False


# --------------------------------------------------------------------------- making one


def make_view(
    parents: Sequence[StoreLike], name: str, spec: ViewSpec, *, overwrite: bool = False
) -> ViewReport:
    """Make (or confirm) the view ``name`` of ``parents`` (versions or views of one local cache
    root) that ``spec`` selects; no shard is read or written."""
    t0 = time.perf_counter()
    if not NAME.fullmatch(name) or name.startswith("v-") or name == mf.LATEST:
        raise ConfigError(f"view name {name!r}; expected letters, digits and '_.+-', not "
                          "starting with 'v-' (the versions' prefix)", field="name")  # fmt: skip
    stores = [mf.find_version(LocalStore(local_path(p.location if isinstance(p, Store) else p)))
              for p in parents]  # fmt: skip
    if not stores:
        raise ConfigError("a view needs at least one parent (--cache)")
    root = Path(stores[0].location).parent
    if any(Path(s.location).parent != root for s in stores) or len(set(stores)) != len(stores):
        raise ConfigError("a view's parents must be distinct versions or views of one cache root",
                          field="cache")  # fmt: skip
    manifests = [mf.read_manifest(s) for s in stores]
    for s, m in zip(stores[1:], manifests[1:], strict=True):
        differ = [k for k in COMPATIBLE if m.get(k) != manifests[0].get(k)]
        if differ:
            raise ConfigError(f"{s.name} and {stores[0].name} differ in {', '.join(differ)}; "
                              "a view merges versions of one config, code and shard schema "
                              "(see ftgn-prep diff)", field="cache")  # fmt: skip
    vid = view_id([m["version_id"] for m in manifests], spec)
    target = root / name
    done = _existing(target, vid, overwrite)
    if done is not None:
        return ViewReport(name=name, path=target, version_id=vid, splits=done, bytes_written=0,
                          seconds=time.perf_counter() - t0, up_to_date=True)  # fmt: skip
    have = {s for m in manifests for s in m["splits"]}
    rows, split_names = select([parent_rows(s, m) for s, m in zip(stores, manifests, strict=True)],
                               sorted(have), spec)  # fmt: skip
    if rows.height == 0:
        raise ConfigError("the selection is empty: no scene of the parents passes it")
    sources: dict[str, dict[str, Any]] = {}
    for s, m in zip(stores, manifests, strict=True):
        found = {s.name: (s, m)} if not is_view(m) else source_versions(s, m)
        sources.update({k: v[1] for k, v in found.items()})
    used = list(dict.fromkeys(rows["_source"].to_list()))
    splits: dict[str, dict[str, Any]] = {}
    parts = []
    for split in split_names:
        entries, part = shard_entries(rows, split, sources)
        parts.append(part)
        cities = Counter(part["city"].to_list())
        splits[split] = {"scenes": part.height, "cities": dict(sorted(cities.items())),
                         "shards": entries}  # fmt: skip
    table = ix.concat([p.select(list(ix.COLUMNS)) for p in parts])
    blob = ix.index_bytes(table)
    first = manifests[0]
    manifest = {
        "schema": mf.VIEW_SCHEMA["schema"], "schema_version": mf.VIEW_MANIFEST_VERSION,
        "kind": "view", "name": name, "version_id": vid,
        **{k: first[k] for k in COMPATIBLE},
        "parents": [{"name": s.name, "version_id": m["version_id"],
                     "kind": "view" if is_view(m) else "version"}
                    for s, m in zip(stores, manifests, strict=True)],
        "sources": [{"name": k, "version_id": sources[k]["version_id"],
                     "inputs": sources[k].get("inputs", {})} for k in used],
        "spec": spec.to_dict(), "splits": splits, "quarantine": [],
        "index": ix.index_entry(blob, table.height),
    }  # fmt: skip
    mf.validate_manifest(manifest, target / mf.MANIFEST)
    written = _write(target, blob, manifest)
    return ViewReport(name=name, path=target, version_id=vid,
                      splits={s: i["scenes"] for s, i in splits.items()}, bytes_written=written,
                      seconds=time.perf_counter() - t0)  # fmt: skip


def _existing(target: Path, vid: str, overwrite: bool) -> dict[str, int] | None:
    """Scenes per split when ``target`` is already this view; None when it is free or may be
    replaced; a :class:`ConfigError` when something else is there."""
    if not target.exists():
        return None
    try:
        theirs = mf.read_manifest(LocalStore(target))
    except CacheError:
        theirs = None
    if theirs is None or not is_view(theirs):
        raise ConfigError(f"{target} exists and is not a view; choose another --name",
                          path=target)  # fmt: skip
    if theirs["version_id"] == vid:
        try:
            if ix.read_index(LocalStore(target), theirs) is not None:
                return {s: i["scenes"] for s, i in theirs["splits"].items()}
        except CacheError:
            pass
        return None  # this view, damaged: made again
    if not overwrite:
        raise ConfigError(f"view {target.name!r} exists with another selection (id "
                          f"{theirs['version_id'][:16]}); pass --overwrite to replace it",
                          path=target)  # fmt: skip
    return None


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _write(target: Path, blob: bytes, manifest: dict[str, Any]) -> int:
    """Write the view under ``.<name>.incomplete-<pid>``, then rename it into place (replacing
    an older view of that name); the bytes written."""
    tmp = target.with_name(f".{target.name}.incomplete-{os.getpid()}")
    old = target.with_name(f".{target.name}.replaced-{os.getpid()}")
    for stale in target.parent.glob(f".{target.name}.*-*"):  # left by a killed run
        pid = stale.name.rsplit("-", 1)[-1]
        if pid.isdigit() and not _alive(int(pid)):
            shutil.rmtree(stale, ignore_errors=True)
    shutil.rmtree(tmp, ignore_errors=True)
    try:
        tmp.mkdir()
        (tmp / ix.INDEX_FILE).write_bytes(blob)
        atomic.write_json_atomic(tmp / mf.MANIFEST, manifest)
        written = sum(f.stat().st_size for f in tmp.iterdir())
        if target.exists():
            os.rename(target, old)
        os.rename(tmp, target)
    except OSError as exc:
        shutil.rmtree(tmp, ignore_errors=True)
        if old.exists() and not target.exists():
            os.rename(old, target)  # the previous view stays
        raise CacheError(f"cannot write the view ({exc.strerror or exc})", path=target) from exc
    shutil.rmtree(old, ignore_errors=True)
    return written
