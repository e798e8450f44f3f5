"""Where a cache lives: a local path, a ``file://`` URL, or (read-only) any fsspec URL.

Writing needs POSIX semantics (a shard is renamed into place, the version folder is ``flock``-ed),
so a cache is *built* on a local or shared POSIX filesystem (NFS, Lustre, GPFS; ``file://`` URLs
are normalized to paths). *Reading* also works from any URL that fsspec understands
(``s3://``, ``gs://``, ``memory://`` ...): the manifest and ``LATEST`` are read through fsspec,
shards through zarr's ``FsspecStore``, and checksums over the same files and bytes as
:func:`ftgn.pipeline.cache.shard.array_checksums`, so a cache built locally and copied to an
object store verifies and reads the same. Object stores need their fsspec package (``s3fs``,
``gcsfs``) and its credentials.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path, PurePosixPath
from typing import Any
from urllib.parse import unquote, urlsplit

from ftgn.errors import CacheError, ConfigError
from ftgn.pipeline.cache import manifest as mf
from ftgn.pipeline.cache.shard import ARRAYS, array_checksums

Root = Path | str
"""A version root: a local ``Path``, or a URL string (never ``file://``: those become paths)."""


def scheme_of(location: str | Path) -> str:
    """URL scheme of ``location`` ('' for a plain path; a Windows drive letter is not one)."""
    if isinstance(location, Path):
        return ""
    scheme = urlsplit(location).scheme
    return scheme if len(scheme) > 1 and "://" in location else ""


def is_remote(location: str | Path) -> bool:
    """True for a URL other than ``file://``."""
    return scheme_of(location) not in ("", "file")


def local_path(location: str | Path) -> Path:
    """A plain path or a ``file://`` URL as a local ``Path``; refuse other URLs for writing."""
    scheme = scheme_of(location)
    if scheme == "":
        return Path(location)
    if scheme == "file":
        parts = urlsplit(str(location))
        if parts.netloc not in ("", "localhost"):
            raise ConfigError(
                f"file URL with host {parts.netloc!r}; mount the share and give its path",
                path=location,
            )
        return Path(unquote(parts.path))
    raise ConfigError(
        f"cannot build a cache at a {scheme}:// URL: object stores have no atomic rename or lock; "
        "build on local or shared POSIX storage (NFS, Lustre), copy the version folder up, and "
        "read it from the URL",
        path=location,
    )


def normalize(location: str | Path) -> Root:
    """``file://`` URLs and plain strings → ``Path``; other URLs stay strings."""
    return str(location).rstrip("/") if is_remote(location) else local_path(location)


def join(root: Root, rel: str) -> Root:
    return f"{root}/{rel}" if isinstance(root, str) else root / rel


def _fs(url: str) -> tuple[Any, str]:
    try:
        from fsspec.core import url_to_fs

        return url_to_fs(url)
    except (ImportError, ValueError) as exc:
        raise ConfigError(f"cannot open {url!r} ({exc})", path=url) from None


def read_text(url: str) -> str | None:
    """Text of a remote file, or None when it does not exist."""
    fs, path = _fs(url)
    try:
        return fs.cat_file(path).decode("utf-8")
    except FileNotFoundError:
        return None
    except (OSError, UnicodeDecodeError) as exc:
        raise CacheError(f"cannot read ({exc})", path=url) from None


def resolve_version(location: str | Path) -> Root:
    """:func:`ftgn.pipeline.cache.manifest.resolve_version` for any location."""
    root = normalize(location)
    if isinstance(root, Path):
        return mf.resolve_version(root)
    fs, path = _fs(root)
    if fs.isfile(f"{path}/{mf.MANIFEST}"):
        return root
    latest = read_text(f"{root}/{mf.LATEST}")
    if latest is not None:
        name = latest.strip()
        if "/" in name or name.startswith("."):
            raise CacheError(f"LATEST names {name!r}; expected a version folder name", path=root)
        return f"{root}/{name}"
    versions = sorted(
        PurePosixPath(d).name
        for d in (fs.ls(path, detail=False) if fs.isdir(path) else [])
        if fs.isfile(f"{d}/{mf.MANIFEST}")
    )
    if len(versions) == 1:
        return f"{root}/{versions[0]}"
    if not versions:
        raise CacheError("no cache version here; run `ftgn-prep build-cache` first", path=root)
    raise CacheError(f"{len(versions)} versions and no LATEST; name one of them", path=root)


def read_manifest(root: Root) -> dict[str, Any]:
    """:func:`ftgn.pipeline.cache.manifest.read_manifest` for any version root."""
    if isinstance(root, Path):
        return mf.read_manifest(root)
    url = f"{root}/{mf.MANIFEST}"
    text = read_text(url)
    if text is None:
        raise CacheError("no manifest.json; not a complete cache version", path=root)
    try:
        manifest = json.loads(text)
    except json.JSONDecodeError as exc:
        raise CacheError(f"unreadable manifest ({exc})", path=url) from None
    mf.validate_manifest(manifest, url)
    return manifest


def open_version(location: str | Path) -> tuple[Root, dict[str, Any]]:
    """(version root, validated manifest) of a version folder or cache root, local or remote."""
    root = resolve_version(location)
    return root, read_manifest(root)


def shard_exists(root: Root, rel: str) -> bool:
    if isinstance(root, Path):
        return (root / rel).is_dir()
    fs, path = _fs(f"{root}/{rel}")
    return bool(fs.isdir(path))


def shard_checksums(root: Root, rel: str) -> dict[str, str]:
    """:func:`ftgn.pipeline.cache.shard.array_checksums` of shard ``rel``, local or remote."""
    if isinstance(root, Path):
        return array_checksums(root / rel)
    fs, base = _fs(f"{root}/{rel}")
    base = base.rstrip("/")
    names = sorted(PurePosixPath(f).relative_to(base).as_posix() for f in fs.find(base))
    blobs = fs.cat([f"{base}/{n}" for n in names], on_error="raise")
    data = {n: blobs[f"{base}/{n}"] for n in names}
    out: dict[str, str] = {}
    for name in [*sorted(ARRAYS), ""]:
        # The same files in the same order as the local rglob: sorted by path components.
        files = [n for n in names if n.startswith(f"{name}/")] if name else ["zarr.json"]
        h = hashlib.sha256()
        for f in sorted(files, key=lambda n: PurePosixPath(n).parts):
            if f in data:
                h.update(f.encode() + b"\0")
                h.update(data[f])
        out[name or "zarr.json"] = h.hexdigest()
    return out
