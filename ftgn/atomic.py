"""Atomic file writes: a temporary sibling, then one rename over the final name.

A reader (or a rerun after a crash) sees either the old file or the new one, never half of one.
The temporary names start with a dot so that a cleanup can find what a killed writer left.
"""

from __future__ import annotations

import json
import os
import uuid
from collections.abc import Callable
from pathlib import Path
from typing import Any


def json_bytes(payload: Any) -> bytes:
    """The bytes :func:`write_json_atomic` writes for ``payload`` (sorted keys, indent 1)."""
    return json.dumps(payload, indent=1, sort_keys=True).encode()


def write_json_atomic(path: Path, payload: Any) -> None:
    """Write JSON (:func:`json_bytes`) to a temporary sibling, fsync, then rename over
    ``path``."""
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    data = json_bytes(payload)
    with open(tmp, "wb") as fh:
        fh.write(data)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)


def write_text_atomic(path: Path, text: str, *, tmp: Path) -> None:
    """Write ``text`` to ``tmp``, then rename it over ``path``."""
    tmp.write_text(text)
    os.replace(tmp, path)


def write_file_atomic(final: Path, write: Callable[[Path], None]) -> Path:
    """``write(tmp)`` a temporary sibling of ``final`` (any library's writer), fsync it, then
    rename it over ``final``; on any failure the temporary goes and ``final`` is untouched. The
    name is our own (not mkstemp) so the file gets the umask's permissions, not 0600."""
    tmp = final.parent / f".{final.name}.{os.getpid()}.{uuid.uuid4().hex}.tmp"
    try:
        write(tmp)
        with open(tmp, "rb") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp, final)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return final
