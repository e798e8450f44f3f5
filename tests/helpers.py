"""Small helpers shared by several test modules."""

from __future__ import annotations

from pathlib import Path


def cache_files(root: Path) -> dict[str, bytes]:
    """Every file under a cache root or version except the locks, by relative path: the unit of
    the byte-identity checks."""
    return {
        p.relative_to(root).as_posix(): p.read_bytes()
        for p in sorted(root.rglob("*"))
        if p.is_file() and p.name != ".lock"
    }
