"""Dataset versions: the version id, the manifest file, and the cache-root layout.

Layout of a cache root::

    ROOT/LATEST                      name of the newest complete version
    ROOT/v-<id16>/manifest.json      the version's manifest (written last, atomically)
    ROOT/v-<id16>/quarantine.jsonl   one JSON line per rejected input file
    ROOT/v-<id16>/<split>/shard-NNNNN.zarr/   shards (Zarr v3 groups)

The version id hashes the sorted content hashes of every input CSV and map, the canonical config,
the shard schema version and the code version; nothing else (no time, host or worker count), so
the same inputs and config always give the same id.
"""

from __future__ import annotations

import hashlib
import json
import os
from functools import cache
from pathlib import Path
from typing import Any

import ftgn
import ftgn.schemas
from ftgn.errors import CacheError
from ftgn.pipeline.config import canonical_json
from ftgn.schemas import load_schema

MANIFEST = "manifest.json"
LATEST = "LATEST"
QUARANTINE = "quarantine.jsonl"
MANIFEST_SCHEMA = load_schema("manifest_v1")
MANIFEST_VERSION: int = MANIFEST_SCHEMA["version"]


SHARD_CODE = (
    "records.py", "config.py", "tracks.py", "scene.py", "graph.py", "maps.py", "augment.py",
    "vectors.py", "formats.py",
    "av1/csv.py", "av1/vector_map.py", "av2/*.py", "cache/shard.py", "cache/build.py",
)  # fmt: skip
"""The pipeline modules whose code decides shard content (relative to ftgn.pipeline)."""


@cache
def code_version() -> str:
    """Package version plus a hash of the code that decides shard content and of the schemas:
    a change there yields a new dataset version; a change to, say, the renderer does not."""
    h = hashlib.sha256()
    pkg_root = Path(__file__).resolve().parents[1]
    schema_root = Path(ftgn.schemas.__file__).resolve().parent
    files = sorted({f for pattern in SHARD_CODE for f in pkg_root.glob(pattern)})
    files += sorted(schema_root.glob("*.json"))
    for f in files:
        h.update(f.name.encode() + b"\0" + f.read_bytes())
    return f"{ftgn.__version__}+{h.hexdigest()[:12]}"


def file_digest(path: Path) -> str:
    with open(path, "rb") as fh:
        return hashlib.file_digest(fh, "sha256").hexdigest()


def inputs_digest(file_hashes: dict[str, str]) -> str:
    """Digest of (relative path, content hash) pairs in sorted order."""
    h = hashlib.sha256()
    for name in sorted(file_hashes):
        h.update(f"{name}\0{file_hashes[name]}\n".encode())
    return h.hexdigest()


def version_id(input_hashes: dict[str, str], config: Any, schema_version: int, code: str) -> str:
    h = hashlib.sha256()
    h.update(inputs_digest(input_hashes).encode())
    h.update(canonical_json(config).encode())
    h.update(f"schema={schema_version};code={code}".encode())
    return h.hexdigest()


def version_dir_name(vid: str) -> str:
    return f"v-{vid[:16]}"


def write_json_atomic(path: Path, payload: Any) -> None:
    """Write JSON to a temporary sibling, fsync, then rename over ``path``."""
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    data = json.dumps(payload, indent=1, sort_keys=True).encode()
    with open(tmp, "wb") as fh:
        fh.write(data)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)


def read_manifest(version_root: Path) -> dict[str, Any]:
    """Load and validate a manifest; typed errors for missing, foreign or unsafe manifests."""
    path = Path(version_root) / MANIFEST
    try:
        manifest = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise CacheError(
            "no manifest.json; not a complete cache version", path=version_root
        ) from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise CacheError(f"unreadable manifest ({exc})", path=path) from None
    validate_manifest(manifest, path)
    return manifest


def validate_manifest(manifest: Any, path: str | Path) -> None:
    """Refuse a foreign, unknown-version, incomplete or unsafe manifest (``path``: for errors)."""
    if not isinstance(manifest, dict) or manifest.get("schema") != MANIFEST_SCHEMA["schema"]:
        raise CacheError("not an ftgn cache manifest", path=path, field="schema")
    if manifest.get("schema_version") != MANIFEST_VERSION:
        raise CacheError(
            f"manifest schema version {manifest.get('schema_version')!r}; this ftgn reads "
            f"version {MANIFEST_VERSION}",
            path=path,
            field="schema_version",
        )
    missing = [k for k in MANIFEST_SCHEMA["required"] if k not in manifest]
    if missing:
        raise CacheError(f"manifest lacks keys {missing}", path=path)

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
            for key, kind in _SHARD_KEYS.items():
                if not isinstance(shard.get(key), kind):
                    raise bad(f"shard entry {shard.get('path')!r} lacks a valid {key!r}", key)
            rel = Path(shard["path"])
            if rel.is_absolute() or ".." in rel.parts or rel.parts[:1] != (split,):
                raise CacheError(
                    f"shard path {shard['path']!r} points outside the cache version; expected "
                    f"{split}/shard-NNNNN.zarr",
                    path=path,
                    field="shards",
                )
    if not isinstance(manifest["quarantine"], list):
        raise bad("'quarantine' is not a list", "quarantine")


_SHARD_KEYS: dict[str, type | tuple[type, ...]] = {
    "path": str, "first_scene": int, "num_scenes": int, "checksum": str, "arrays": dict,
}  # fmt: skip
"""Keys every shard entry must have, with their JSON types."""


def resolve_version(path: str | Path) -> Path:
    """A version folder, or a cache root (then its LATEST version, or its only one)."""
    p = Path(path)
    if (p / MANIFEST).is_file():
        return p
    latest = p / LATEST
    if latest.is_file():
        name = latest.read_text(encoding="utf-8").strip()
        if "/" in name or name.startswith("."):
            raise CacheError(f"LATEST names {name!r}; expected a version folder name", path=latest)
        return p / name
    versions = list_versions(p)
    if len(versions) == 1:
        return versions[0]
    if not versions:
        raise CacheError("no cache version here; run `ftgn-prep build-cache` first", path=p)
    raise CacheError(f"{len(versions)} versions and no LATEST; name one of them", path=p)


def list_versions(root: str | Path) -> list[Path]:
    p = Path(root)
    if not p.is_dir():
        return []
    return sorted(d for d in p.iterdir() if d.is_dir() and (d / MANIFEST).is_file())


def explain_difference(old: dict[str, Any], new: dict[str, Any]) -> list[str]:
    """Human-readable reasons why two manifests (or build plans) are different versions."""
    reasons = []
    if old.get("code_version") != new.get("code_version"):
        reasons.append(f"code version {old.get('code_version')} → {new.get('code_version')}")
    if old.get("schema_version") != new.get("schema_version"):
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
