"""Lineage and differences: the versions and views of a cache root as a tree, and what differs
between two of them.

Both read only manifests and scene indexes (a version without an index file gets one in memory),
from any store. Dates are the manifest file's modification time (a version is content-addressed,
so its manifest holds no date): when the version was completed, or the view made.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from datetime import UTC, datetime
from typing import Any

import polars as pl

from ftgn.errors import CacheError, ConfigError
from ftgn.pipeline.cache.index import columns as ix
from ftgn.pipeline.cache.index.scene_index import index_table
from ftgn.pipeline.cache.read.shard_sources import is_view
from ftgn.pipeline.cache.store import manifest as mf
from ftgn.pipeline.cache.store.backends import LocalStore, Store, StoreLike, as_store


@dataclass(frozen=True, kw_only=True)
class Parent:
    name: str
    version_id: str
    status: str
    """``ok``, ``missing`` or ``replaced`` (that folder now holds another version)."""


@dataclass(kw_only=True)
class VersionInfo:
    """One version or view of a root, as ``versions --tree`` shows it."""

    name: str
    kind: str
    """``version`` or ``view``."""
    version_id: str
    scenes: dict[str, int]
    bytes: int
    """Bytes of the folder itself (a view: its manifest and index only)."""
    reads_bytes: int
    """Bytes of the shards it reads (a view: its sources' shards)."""
    modified: datetime | None
    latest: bool = False
    parents: list[Parent] = field(default_factory=list)
    children: list[VersionInfo] = field(default_factory=list)
    also_of: list[str] = field(default_factory=list)
    """Its other parents, when it hangs under its first."""


def modified(store: Store, rel: str) -> datetime | None:
    """Modification time of file ``rel`` (None when the store does not say)."""
    if isinstance(store, LocalStore):
        return datetime.fromtimestamp((store.path / rel).stat().st_mtime, tz=UTC)
    fs, base = getattr(store, "fs", None), getattr(store, "path", None)
    try:
        info = fs.info(f"{base}/{rel}") if fs is not None else {}
    except Exception:  # a store may not support info()
        return None
    for key in ("mtime", "LastModified", "updated", "created"):
        value = info.get(key)
        if isinstance(value, datetime):
            return value if value.tzinfo else value.replace(tzinfo=UTC)
        if isinstance(value, int | float):
            return datetime.fromtimestamp(value, tz=UTC)
    return None


def describe(store: Store, manifest: Mapping[str, Any], latest: str | None) -> VersionInfo:
    root = store.parent()
    parents = []
    for p in manifest.get("parents", []):
        try:
            theirs = mf.read_manifest(root.child(p["name"]))["version_id"]
        except CacheError:
            theirs = None
        status = "missing" if theirs is None else "ok" if theirs == p["version_id"] else "replaced"
        parents.append(Parent(name=p["name"], version_id=p["version_id"], status=status))
    reads = sum(s.get("bytes", 0) for i in manifest["splits"].values() for s in i["shards"])
    return VersionInfo(
        name=store.name, kind="view" if is_view(manifest) else "version",
        version_id=manifest["version_id"],
        scenes={s: int(i["scenes"]) for s, i in sorted(manifest["splits"].items())},
        bytes=sum(store.files().values()), reads_bytes=reads,
        modified=modified(store, mf.MANIFEST), latest=store.name == latest, parents=parents,
    )  # fmt: skip


def version_tree(root: StoreLike) -> list[VersionInfo]:
    """The versions of ``root`` with the views made from them as children (a view with several
    parents under its first present one), oldest first; views without a present parent at the
    top, after the versions."""
    store = as_store(root)
    latest = mf.read_latest(store)
    infos = {v.name: describe(v, mf.read_manifest(v), latest) for v in mf.list_versions(store)}
    if not infos:
        raise CacheError("no cache versions here", path=store.where())
    tops = []
    for info in infos.values():
        present = [p.name for p in info.parents if p.status == "ok" and p.name in infos]
        if present:
            infos[present[0]].children.append(info)
            info.also_of = present[1:]
        else:
            tops.append(info)

    def order(i: VersionInfo) -> tuple[int, datetime, str]:
        when = i.modified or datetime.min.replace(tzinfo=UTC)
        return (i.kind == "view", when, i.name)

    for info in infos.values():
        info.children.sort(key=order)
    return sorted(tops, key=order)


# --------------------------------------------------------------------------- diff


def _flat(d: Any, prefix: str) -> dict[str, Any]:
    if isinstance(d, dict):
        out: dict[str, Any] = {}
        for k, v in d.items():
            out.update(_flat(v, f"{prefix}{k}."))
        return out
    return {prefix[:-1]: d}


def _maps(store: Store, manifest: Mapping[str, Any]) -> dict[str, list[str]]:
    """City → sha256 of its map file(s): a version's own, a view's sources' (AV2: none)."""
    inputs = [s.get("inputs", {}) for s in manifest["sources"]] if is_view(manifest) else [
        manifest.get("inputs", {})
    ]  # fmt: skip
    out: dict[str, set[str]] = {}
    for i in inputs:
        for city, m in i.get("maps", {}).items():
            out.setdefault(city, set()).add(m["sha256"])
    return {c: sorted(v) for c, v in sorted(out.items())}


def _changes(a: Mapping[str, Any], b: Mapping[str, Any]) -> dict[str, list[str]]:
    keys_a, keys_b = set(a), set(b)
    both = keys_a & keys_b
    return {"added": sorted(keys_b - keys_a), "removed": sorted(keys_a - keys_b),
            "changed": sorted(k for k in both if a[k] != b[k])}  # fmt: skip


def _inputs(table: pl.DataFrame) -> tuple[dict[str, tuple[str, ...]], int]:
    """Input file → its hashes (a merged view may hold one path from two raw folders); and how
    many inputs have no known hash."""
    rows = table.select("source_file", "source_sha256").drop_nulls("source_file")
    unknown = rows["source_sha256"].null_count()
    grouped = rows.drop_nulls().group_by("source_file").agg(pl.col("source_sha256").unique().sort())
    known = {f: tuple(h) for f, h in grouped.iter_rows()}
    for f in rows.filter(pl.col("source_sha256").is_null())["source_file"].to_list():
        known.setdefault(f, ())
    return known, unknown


def open_named(root: Store, name: str) -> tuple[Store, dict[str, Any]]:
    """Version or view ``name`` of ``root``."""
    store = root.child(name)
    if "/" in name or name.startswith(".") or not store.is_file(mf.MANIFEST):
        names = [v.name for v in mf.list_versions(root)]
        raise ConfigError(f"no version or view named {name!r} in {root.where()}; it has {names}",
                          path=root.where())  # fmt: skip
    return store, mf.read_manifest(store)


def diff_versions(root: StoreLike, a: str, b: str) -> dict[str, Any]:
    """What differs from version or view ``a`` to ``b`` of ``root`` (JSON-able): manifest fields
    (kind, layout, code and shard schema versions, config, a view's spec), maps and inputs
    (added, removed, changed by hash) and scenes per split (added, removed)."""
    store = as_store(root)
    (sa, ma), (sb, mb) = open_named(store, a), open_named(store, b)
    fields = []
    for key in ("kind", "schema_version", "format", "code_version", "shard_schema_version"):
        default = "version" if key == "kind" else None
        va, vb = ma.get(key, default), mb.get(key, default)
        if va != vb:
            fields.append({"field": key, "a": va, "b": vb})
    ia, ib = (m.get("index", {}).get("schema_version") for m in (ma, mb))
    if ia != ib:
        fields.append({"field": "index.schema_version", "a": ia, "b": ib})
    for section in ("config", "spec"):
        fa, fb = (_flat(m.get(section, {}), f"{section}.") for m in (ma, mb))
        for key in sorted(set(fa) | set(fb)):
            if fa.get(key) != fb.get(key):
                fields.append({"field": key, "a": fa.get(key), "b": fb.get(key)})
    ta, tb = index_table(sa, ma), index_table(sb, mb)
    (files_a, unknown_a), (files_b, unknown_b) = _inputs(ta), _inputs(tb)
    inputs = _changes(files_a, files_b)
    inputs["changed"] = [f for f in inputs["changed"] if files_a[f] and files_b[f]]
    inputs_unknown = unknown_a + unknown_b
    scenes = {}
    for split in sorted(set(ma["splits"]) | set(mb["splits"])):
        ids_a = set(ix.scenes_of(ta, split)["scene_id"].to_list())
        ids_b = set(ix.scenes_of(tb, split)["scene_id"].to_list())
        scenes[split] = {"a": len(ids_a), "b": len(ids_b), "added": sorted(ids_b - ids_a),
                         "removed": sorted(ids_a - ids_b)}  # fmt: skip

    def who(s: Store, m: Mapping[str, Any]) -> dict[str, Any]:
        return {"name": s.name, "kind": m.get("kind", "version"), "version_id": m["version_id"],
                "parents": [p["name"] for p in m.get("parents", [])]}  # fmt: skip

    return {
        "a": who(sa, ma),
        "b": who(sb, mb),
        "same_version": ma["version_id"] == mb["version_id"],
        "fields": fields,
        "maps": _changes(_maps(sa, ma), _maps(sb, mb)),
        "inputs": {**inputs, "without_hash": inputs_unknown},
        "scenes": scenes,
    }
