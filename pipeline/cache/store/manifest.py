"""A version's manifest and the layout of a cache root: read from any store, written locally.

Layout of a cache root::

    ROOT/LATEST                      name of the newest complete version
    ROOT/v-<id16>/manifest.json      the version's manifest (written last, atomically)
    ROOT/v-<id16>/quarantine.jsonl   one JSON line per rejected input file
    ROOT/v-<id16>/<split>/shard-NNNNN.zarr/   shards (Zarr v3 groups)

Reading goes through a :class:`~ftgn.pipeline.cache.store.backends.Store`, so a local root and a URL
resolve and validate alike; writing is local (a build needs rename and ``flock``). The quarantine
file, the manifest and then ``LATEST`` are each replaced atomically, in that order, so a reader
never finds a manifest whose quarantine or shards are not there yet.
"""

from __future__ import annotations

import json
from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path, PurePosixPath
from typing import TYPE_CHECKING, Any

from ftgn import atomic
from ftgn.errors import CacheError
from ftgn.pipeline.cache.store.backends import Store, StoreLike, as_store
from ftgn.schemas import load_schema
from ftgn.schemas.derived import load_derived_schema

if TYPE_CHECKING:
    from ftgn.pipeline.cache.builder.shard_worker import ShardResult

MANIFEST = "manifest.json"
LATEST = "LATEST"
QUARANTINE = "quarantine.jsonl"
MANIFEST_SCHEMA = load_schema("manifest_v1")
MANIFEST_VERSION: int = MANIFEST_SCHEMA["version"]
VIEW_SCHEMA = load_derived_schema("view_manifest_v2")
VIEW_MANIFEST_VERSION: int = VIEW_SCHEMA["version"]
"""A view's manifest (``views/make.py``) has its own layout version, so that an ftgn that reads only
version 1 refuses a view by its version instead of looking for shards in the view's folder."""


@dataclass(frozen=True, kw_only=True)
class ShardEntry:
    """One shard as a (validated) manifest lists it."""

    path: str
    first_scene: int
    num_scenes: int
    checksum: str
    arrays: dict[str, str]


def shard_entries(manifest: Mapping[str, Any], split: str) -> list[ShardEntry]:
    """The shards of ``split``, in order, from a manifest that :func:`validate_manifest` passed."""
    return [
        ShardEntry(path=s["path"], first_scene=s["first_scene"], num_scenes=s["num_scenes"],
                   checksum=s["checksum"], arrays=dict(s["arrays"]))
        for s in manifest["splits"][split]["shards"]
    ]  # fmt: skip


# --------------------------------------------------------------------------- reading


def read_manifest(where: StoreLike) -> dict[str, Any]:
    """Load and validate a version's manifest; typed errors for missing, foreign or unsafe ones."""
    store = as_store(where)
    try:
        manifest: dict[str, Any] = json.loads(store.read_bytes(MANIFEST).decode("utf-8"))
    except FileNotFoundError:
        raise CacheError(
            "no manifest.json; not a complete cache version", path=store.where()
        ) from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise CacheError(f"unreadable manifest ({exc})", path=store.where(MANIFEST)) from None
    validate_manifest(manifest, store.where(MANIFEST))
    return manifest


def validate_manifest(manifest: Any, path: str | Path) -> None:
    """Refuse a foreign, unknown-version, incomplete or unsafe manifest (``path``: for errors)."""
    if not isinstance(manifest, dict) or manifest.get("schema") != MANIFEST_SCHEMA["schema"]:
        raise CacheError("not an ftgn cache manifest", path=path, field="schema")
    view = manifest.get("schema_version") == VIEW_MANIFEST_VERSION
    if manifest.get("schema_version") != MANIFEST_VERSION and not view:
        raise CacheError(
            f"manifest schema version {manifest.get('schema_version')!r}; this ftgn reads "
            f"version {MANIFEST_VERSION} (and {VIEW_MANIFEST_VERSION} for a view)",
            path=path,
            field="schema_version",
        )
    required = (VIEW_SCHEMA if view else MANIFEST_SCHEMA)["required"]
    missing = [k for k in required if k not in manifest]
    if missing:
        raise CacheError(f"manifest lacks keys {missing}", path=path)
    if view and manifest["kind"] != VIEW_SCHEMA["kind"]:
        raise CacheError(f"manifest kind {manifest['kind']!r}; expected 'view'", path=path,
                         field="kind")  # fmt: skip

    def bad(what: str, field: str) -> CacheError:
        return CacheError(f"manifest {what}", path=path, field=field)

    splits = manifest["splits"]
    if not isinstance(splits, dict):
        raise bad("'splits' is not a mapping of split → shards", "splits")
    for split, info in splits.items():
        if not isinstance(info, dict) or not isinstance(info.get("shards"), list):
            raise bad(f"split {split!r} has no list of shards", "shards")
        if not isinstance(info.get("scenes"), int):
            raise bad(f"split {split!r} has no integer scene count", "scenes")
        for shard in info["shards"]:
            if not isinstance(shard, dict):
                raise bad(f"split {split!r} lists a shard that is not an object", "shards")
            for key, kind in (_VIEW_SHARD_KEYS if view else _SHARD_KEYS).items():
                if not isinstance(shard.get(key), kind):
                    raise bad(f"shard entry {shard.get('path')!r} lacks a valid {key!r}", key)
            rel = PurePosixPath(shard["path"])
            if view:
                _validate_view_shard(shard, path)
            elif rel.is_absolute() or ".." in rel.parts or rel.parts[:1] != (split,):
                raise CacheError(
                    f"shard path {shard['path']!r} points outside the cache version; expected "
                    f"{split}/shard-NNNNN.zarr",
                    path=path,
                    field="shards",
                )
    if not isinstance(manifest["quarantine"], list):
        raise bad("'quarantine' is not a list", "quarantine")
    if view:
        for key in ("parents", "sources"):
            items = manifest[key]
            named = (isinstance(p, dict) and _plain_name(p.get("name"))
                     and isinstance(p.get("version_id"), str) for p in items)  # fmt: skip
            if not isinstance(items, list) or not all(named):
                raise bad(f"{key!r} is not a list of {{name, version_id}}", key)


_SHARD_KEYS: dict[str, type | tuple[type, ...]] = {
    "path": str, "first_scene": int, "num_scenes": int, "checksum": str, "arrays": dict,
}  # fmt: skip
"""Keys every shard entry must have, with their JSON types."""
_VIEW_SHARD_KEYS = {**_SHARD_KEYS, "source": str, "source_scenes": int}
"""A view's shard entry also names its source version and the shard's own scene count."""


def _plain_name(name: Any) -> bool:
    """A folder name directly under the cache root (no path, not hidden)."""
    return isinstance(name, str) and bool(name) and "/" not in name and not name.startswith(".")


def _validate_view_shard(shard: dict[str, Any], path: str | Path) -> None:
    """A view's shard entry stays inside one source version of the same root, and its rows are
    strictly ascending rows of that shard."""
    rel = PurePosixPath(shard["path"])
    if not _plain_name(shard["source"]):
        raise CacheError(f"shard source {shard['source']!r} is not a version folder name",
                         path=path, field="source")  # fmt: skip
    if rel.is_absolute() or ".." in rel.parts or len(rel.parts) != 2:
        raise CacheError(
            f"shard path {shard['path']!r} points outside its source version; expected "
            "<split>/shard-NNNNN.zarr",
            path=path,
            field="shards",
        )
    rows, n = shard.get("rows"), shard["source_scenes"]
    if rows is None:
        if shard["num_scenes"] != n:
            raise CacheError(f"shard entry {shard['path']!r} takes all {n} rows but says "
                             f"{shard['num_scenes']} scenes", path=path, field="rows")  # fmt: skip
        return
    ok = isinstance(rows, list) and all(isinstance(r, int) for r in rows)
    if (
        not ok
        or len(rows) != shard["num_scenes"]
        or any(not 0 <= a < b <= n for a, b in zip(rows, [*rows[1:], n], strict=True))
    ):
        raise CacheError(
            f"shard entry {shard['source']}/{shard['path']} rows are not {shard['num_scenes']} "
            f"strictly ascending rows of its {n} scenes",
            path=path,
            field="rows",
        )


def read_latest(root: Store) -> str | None:
    """The version name that ``root``'s LATEST holds (None without a LATEST)."""
    try:
        return root.read_bytes(LATEST).decode("utf-8", errors="replace").strip()
    except FileNotFoundError:
        return None
    except OSError as exc:
        raise CacheError(f"cannot read ({exc})", path=root.where(LATEST)) from None


def find_version(where: StoreLike) -> Store:
    """A version folder, or a cache root (then its LATEST version, or its only one)."""
    store = as_store(where)
    if store.is_file(MANIFEST):
        return store
    name = read_latest(store)
    if name is not None:
        if "/" in name or name.startswith("."):
            raise CacheError(
                f"LATEST names {name!r}; expected a version folder name", path=store.where(LATEST)
            )
        return store.child(name)
    versions = list_versions(store)
    if len(versions) == 1:
        return versions[0]
    if not versions:
        raise CacheError(
            "no cache version here; run `ftgn-prep build-cache` first", path=store.where()
        )
    raise CacheError(
        f"{len(versions)} versions and no LATEST; name one of them", path=store.where()
    )


def resolve_version(location: str | Path) -> Path | str:
    """The location (a ``Path``, or a URL) of :func:`find_version`'s version folder."""
    return find_version(location).location


def list_versions(root: StoreLike) -> list[Store]:
    """The complete versions (folders with a manifest) under a cache root, by name."""
    store = as_store(root)
    return [
        store.child(e.name)
        for e in store.entries()
        if e.is_dir and store.is_file(f"{e.name}/{MANIFEST}")
    ]


def explain_difference(old: dict[str, Any], new: dict[str, Any]) -> list[str]:
    """Human-readable reasons why two manifests (or build plans) are different versions."""
    reasons = []
    if old.get("code_version") != new.get("code_version"):
        reasons.append(f"code version {old.get('code_version')} → {new.get('code_version')}")
    if old.get("shard_schema_version") != new.get("shard_schema_version"):
        reasons.append("shard schema version changed")

    def flat(d: Any, prefix: str = "") -> dict[str, Any]:
        if isinstance(d, dict):
            out: dict[str, Any] = {}
            for k, v in d.items():
                out.update(flat(v, f"{prefix}{k}."))
            return out
        return {prefix[:-1]: d}

    a, b = flat(old.get("config", {})), flat(new.get("config", {}))
    for key in sorted(set(a) | set(b)):
        if a.get(key) != b.get(key):
            reasons.append(f"config {key}: {a.get(key)!r} → {b.get(key)!r}")
    ia, ib = old.get("inputs", {}), new.get("inputs", {})
    for city in sorted(set(ia.get("maps", {})) | set(ib.get("maps", {}))):
        if ia.get("maps", {}).get(city) != ib.get("maps", {}).get(city):
            reasons.append(f"map of {city} changed")
    for split in sorted(set(ia.get("splits", {})) | set(ib.get("splits", {}))):
        sa, sb = ia.get("splits", {}).get(split, {}), ib.get("splits", {}).get(split, {})
        if sa.get("digest") != sb.get("digest"):
            reasons.append(
                f"inputs of split {split!r} changed "
                f"({sa.get('files', 0)} → {sb.get('files', 0)} files)"
            )
    return reasons


# --------------------------------------------------------------------------- writing (local)


def write_manifest(
    version_root: Path, base: Mapping[str, Any], results: Sequence[ShardResult]
) -> None:
    """Write the quarantine file, the manifest (``base`` plus shards and quarantine) and then
    LATEST, each atomically; a failed write (a full disk) is a :class:`CacheError`."""
    results = sorted(results, key=lambda r: (r.split, r.index))
    splits: dict[str, Any] = {}
    for r in results:
        s = splits.setdefault(r.split, {"scenes": 0, "cities": Counter(), "shards": []})
        s["shards"].append(
            {"path": r.path, "first_scene": s["scenes"], "num_scenes": r.num_scenes,
             "checksum": r.checksum, "arrays": r.checksums, "bytes": r.bytes}
        )  # fmt: skip
        s["scenes"] += r.num_scenes
        s["cities"].update(r.cities)
    for s in splits.values():
        s["cities"] = dict(sorted(s["cities"].items()))
    quarantine = sorted((q for r in results for q in r.quarantine),
                        key=lambda q: (q["split"], q["file"]))  # fmt: skip
    manifest = {
        "schema": MANIFEST_SCHEMA["schema"], "schema_version": MANIFEST_VERSION, **base,
        "splits": splits, "quarantine": quarantine,
    }  # fmt: skip
    try:
        qpath = version_root / QUARANTINE
        lines = "".join(json.dumps(q, sort_keys=True) + "\n" for q in quarantine)
        atomic.write_text_atomic(qpath, lines, tmp=qpath.with_name(f".{qpath.name}.tmp"))
        atomic.write_json_atomic(version_root / MANIFEST, manifest)
        atomic.write_text_atomic(
            version_root.parent / LATEST, version_root.name + "\n", tmp=_latest_tmp(version_root)
        )
    except OSError as exc:
        raise CacheError(
            f"cannot write the manifest ({exc.strerror or exc}); free space, then rerun to finish",
            path=version_root / MANIFEST,
        ) from exc


def stale_temporaries(version_root: Path) -> list[Path]:
    """What a manifest write cut short may have left (only this version's builder writes them)."""
    return [*version_root.glob(".*.tmp*"), _latest_tmp(version_root)]


def _latest_tmp(version_root: Path) -> Path:
    """The temporary LATEST of one version: named by the version, so that only the holder of
    that version's lock writes (or removes) it."""
    return version_root.parent / f".{LATEST}.tmp-{version_root.name}"
