"""Where a cache lives: one :class:`Store` interface over a local folder or any fsspec URL.

Everything that *reads* a cache (version resolution, the manifest, shard checksums, decoding,
``verify``, ``stats``) goes through a :class:`Store`, so a local path, a ``file://`` URL and a
``memory://`` / ``s3://`` / ``gs://`` URL read, verify and checksum alike
(``tests/test_store_conformance.py`` runs one suite against both implementations).

*Writing* needs POSIX semantics (a shard is renamed into place, the version folder is ``flock``-ed),
so a cache is built on a local or shared POSIX filesystem (NFS, Lustre, GPFS) through plain paths:
:func:`local_path` turns a path or ``file://`` URL into one and refuses object-store URLs. Object
stores need their fsspec package (``s3fs``, ``gcsfs``) and its credentials.

Keys inside a store are relative POSIX paths (``"train/shard-00000.zarr/zarr.json"``); ``""`` is
the store's own folder.
"""

from __future__ import annotations

import abc
import os
from dataclasses import dataclass
from pathlib import Path, PurePosixPath
from typing import TYPE_CHECKING, Any
from urllib.parse import unquote, urlsplit

from ftgn.errors import ConfigError

if TYPE_CHECKING:  # zarr is imported where a group is opened: ~0.3 s a process otherwise
    import zarr


@dataclass(frozen=True, kw_only=True)
class Entry:
    """One item of a folder listing."""

    name: str
    is_dir: bool


class Store(abc.ABC):
    """A folder of a cache (a root, a version, a shard), local or remote, read-only."""

    @property
    @abc.abstractmethod
    def location(self) -> Path | str:
        """The folder itself: a ``Path`` for a local store, the URL for a remote one."""

    @abc.abstractmethod
    def where(self, rel: str = "") -> str:
        """Path or URL of ``rel``, for messages and for zarr."""

    @abc.abstractmethod
    def child(self, rel: str) -> Store:
        """The store of the sub-folder ``rel``."""

    @abc.abstractmethod
    def parent(self) -> Store:
        """The store of the folder above this one."""

    @abc.abstractmethod
    def is_file(self, rel: str) -> bool: ...

    @abc.abstractmethod
    def is_dir(self, rel: str = "") -> bool: ...

    @abc.abstractmethod
    def read_bytes(self, rel: str) -> bytes:
        """Content of file ``rel``; ``FileNotFoundError`` when it does not exist."""

    @abc.abstractmethod
    def entries(self, rel: str = "") -> list[Entry]:
        """The items directly inside folder ``rel``, sorted by name (empty when it is missing)."""

    @abc.abstractmethod
    def files(self, rel: str = "") -> dict[str, int]:
        """Every file below folder ``rel`` (keys relative to it) → its size in bytes."""

    @abc.abstractmethod
    def read_many(self, rel: str, names: list[str]) -> dict[str, bytes]:
        """Contents of files ``names`` (relative to folder ``rel``), in one request where the
        backend can."""

    @abc.abstractmethod
    def open_group(self, rel: str) -> zarr.Group:
        """The Zarr v3 group at ``rel``, read-only."""

    @property
    def name(self) -> str:
        """The last component of the folder's path."""
        return PurePosixPath(self.where()).name

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.where()!r})"

    def __eq__(self, other: object) -> bool:
        return (
            isinstance(other, Store) and type(other) is type(self) and other.where() == self.where()
        )

    def __hash__(self) -> int:
        return hash((type(self), self.where()))


class LocalStore(Store):
    """A folder on a local or mounted POSIX filesystem."""

    def __init__(self, path: Path) -> None:
        self.path = Path(path)

    @property
    def location(self) -> Path:
        return self.path

    def where(self, rel: str = "") -> str:
        return str(self.path / rel) if rel else str(self.path)

    def child(self, rel: str) -> LocalStore:
        return LocalStore(self.path / rel)

    def parent(self) -> LocalStore:
        return LocalStore(self.path.parent)

    def is_file(self, rel: str) -> bool:
        return (self.path / rel).is_file()

    def is_dir(self, rel: str = "") -> bool:
        return (self.path / rel).is_dir()

    def read_bytes(self, rel: str) -> bytes:
        return (self.path / rel).read_bytes()

    def entries(self, rel: str = "") -> list[Entry]:
        base = self.path / rel
        if not base.is_dir():
            return []
        return [Entry(name=p.name, is_dir=p.is_dir()) for p in sorted(base.iterdir())]

    def files(self, rel: str = "") -> dict[str, int]:
        # os.scandir, not Path.rglob: a shard's ~60 files are listed in ~1 ms instead of ~20 ms
        # of pathlib objects (the reader lists every shard it decodes).
        found: dict[str, int] = {}
        todo = [("", str(self.path / rel))]
        while todo:
            prefix, folder = todo.pop()
            try:
                entries = list(os.scandir(folder))
            except (FileNotFoundError, NotADirectoryError):
                continue
            for entry in entries:
                key = prefix + entry.name
                if entry.is_dir():
                    todo.append((key + "/", entry.path))
                elif entry.is_file():
                    found[key] = entry.stat().st_size
        return {k: found[k] for k in sorted(found, key=lambda k: k.split("/"))}

    def read_many(self, rel: str, names: list[str]) -> dict[str, bytes]:
        base = self.path / rel
        return {n: (base / n).read_bytes() for n in names}

    def open_group(self, rel: str) -> zarr.Group:
        import zarr

        return zarr.open_group(self.where(rel), mode="r", zarr_format=3)


class FsspecStore(Store):
    """A folder behind any fsspec URL (``memory://``, ``s3://``, ``gs://`` ...)."""

    def __init__(self, url: str, *, fs: Any = None, path: str | None = None) -> None:
        self.url = url.rstrip("/")
        if fs is None or path is None:
            try:
                from fsspec.core import url_to_fs

                fs, path = url_to_fs(self.url)
            except (ImportError, ValueError) as exc:
                raise ConfigError(f"cannot open {url!r} ({exc})", path=url) from None
        self.fs: Any = fs
        self.path: str = str(path).rstrip("/")

    @property
    def location(self) -> str:
        return self.url

    def where(self, rel: str = "") -> str:
        return f"{self.url}/{rel}" if rel else self.url

    def _at(self, rel: str) -> str:
        return f"{self.path}/{rel}" if rel else self.path

    def child(self, rel: str) -> FsspecStore:
        return FsspecStore(self.where(rel), fs=self.fs, path=self._at(rel))

    def parent(self) -> FsspecStore:
        url, path = self.url.rsplit("/", 1)[0], self.path.rsplit("/", 1)[0]
        return FsspecStore(url, fs=self.fs, path=path)

    def is_file(self, rel: str) -> bool:
        return bool(self.fs.isfile(self._at(rel)))

    def is_dir(self, rel: str = "") -> bool:
        return bool(self.fs.isdir(self._at(rel)))

    def read_bytes(self, rel: str) -> bytes:
        return bytes(self.fs.cat_file(self._at(rel)))

    def entries(self, rel: str = "") -> list[Entry]:
        if not self.is_dir(rel):
            return []
        found = self.fs.ls(self._at(rel), detail=True)
        return sorted(
            (Entry(name=PurePosixPath(e["name"]).name, is_dir=e["type"] == "directory")
             for e in found),
            key=lambda e: e.name,
        )  # fmt: skip

    def files(self, rel: str = "") -> dict[str, int]:
        base = self._at(rel)
        if not self.fs.isdir(base):
            return {}
        found = self.fs.find(base, detail=True)
        return {
            PurePosixPath(name).relative_to(base).as_posix(): int(info.get("size") or 0)
            for name, info in sorted(found.items())
            if info.get("type") != "directory"
        }

    def read_many(self, rel: str, names: list[str]) -> dict[str, bytes]:
        if not names:
            return {}
        base = self._at(rel)
        blobs = self.fs.cat([f"{base}/{n}" for n in names], on_error="raise")
        return {n: bytes(blobs[f"{base}/{n}"]) for n in names}

    def open_group(self, rel: str) -> zarr.Group:
        import zarr

        return zarr.open_group(self.where(rel), mode="r", zarr_format=3)


StoreLike = Store | Path | str
"""What the reading functions take: a store, a local path, or a URL."""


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


def as_store(where: StoreLike) -> Store:
    """A store as it is; a path or ``file://`` URL as a :class:`LocalStore`; any other URL as an
    :class:`FsspecStore`."""
    if isinstance(where, Store):
        return where
    if is_remote(where):
        return FsspecStore(str(where))
    return LocalStore(local_path(where))
