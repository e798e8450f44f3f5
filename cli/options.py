"""The options both tools share (``--cache ROOT``, a render's framing) and the checks of the paths
a command is given."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from ftgn.errors import ConfigError
from ftgn.pipeline.cache.store.backends import is_remote, local_path

CacheToRead = Annotated[
    str | None,
    typer.Option(
        "--cache",
        metavar="ROOT",
        help="Cache root or version folder: a path or a URL (s3://, gs://, ...). Required.",
        show_default=False,
    ),
]
"""``--cache ROOT`` of the commands that read a cache."""


def cache_option(cache: str | None, command: str) -> str:
    """``--cache ROOT``, which these commands require (a usage error naming the command)."""
    if cache is None:
        raise ConfigError(f"missing option '--cache' (see '{command} --help')")
    return cache


CACHE_ENTRIES = ("manifest.json", "LATEST", ".lock")


def holds_cache(folder: Path) -> bool:
    """Whether a local folder is a cache version (a manifest) or a cache root (LATEST, a lock, or
    a ``v-<id>`` version folder), complete or not."""
    if any((folder / name).exists() for name in CACHE_ENTRIES):
        return True
    return any(p.name.startswith("v-") and p.is_dir() for p in folder.iterdir())


def cache_to_read(location: str) -> str:
    """A local cache to read must exist and be a cache (a URL is checked when it is read): a
    missing path, a file, or a folder that holds no cache (a raw release, an empty folder) is a
    usage error, exit 2."""
    if is_remote(location):
        return location
    path = local_path(location)
    if not path.exists():
        raise ConfigError("cache not found", path=path)
    if not path.is_dir():
        raise ConfigError("is a file; expected a cache root or version folder", path=path)
    if not holds_cache(path):
        raise ConfigError(
            "not an ftgn cache (no manifest.json, no LATEST, no v-<id> version folder); "
            "build one with `ftgn-prep build-cache RAW --cache ROOT`",
            path=path,
        )
    return location


def cache_to_build(location: str) -> Path:
    """A cache root to build into: new, empty, or a cache root already (then the build resumes
    or adds a version); a file, a version folder or a folder of other files is refused."""
    path = local_path(location)
    if not path.exists():
        return path
    if not path.is_dir():
        raise ConfigError("is a file; expected a folder for the cache root", path=path)
    if (path / "manifest.json").exists():
        raise ConfigError("is a cache version folder; build into its cache root", path=path)
    if any(path.iterdir()) and not holds_cache(path):
        raise ConfigError(
            "holds other files and no cache; build into a new or empty folder", path=path
        )
    return path


def existing_folder(path: Path, what: str) -> Path:
    """A folder that must be there: missing or a file is a usage error (exit 2)."""
    if not path.exists():
        raise ConfigError(f"{what} not found", path=path)
    if not path.is_dir():
        raise ConfigError(f"is a file; expected the {what}", path=path)
    return path


def existing_file(path: Path, what: str) -> Path:
    """A file that must be there: missing or a folder is a usage error (exit 2)."""
    if not path.exists():
        raise ConfigError(f"{what} not found", path=path)
    if path.is_dir():
        raise ConfigError(f"is a folder; expected the {what}", path=path)
    return path


Radius = Annotated[
    float | None,
    typer.Option(min=1.0, help="Draw a square of this many metres around the AGENT's last "
                 "observed point.", show_default="framed on the AGENT's track and predictions"),
]  # fmt: skip
"""``render``'s framing (both tools)."""


WholeScene = Annotated[
    bool, typer.Option("--whole-scene", help="Frame every agent of the scene instead.")
]
