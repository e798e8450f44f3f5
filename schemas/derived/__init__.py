"""Layouts of what ftgn derives from shards (the scene index, views), as data files.

They live apart from ``schemas/*.json`` on purpose: the code version hashes those (they decide
shard content), and a change to how scenes are indexed or selected must not make every cache
stale. A view's id hashes the scene index's version and definitions instead.
"""

from __future__ import annotations

import json
from functools import cache
from importlib import resources
from typing import Any


@cache
def load_derived_schema(name: str) -> dict[str, Any]:
    """Parsed ``schemas/derived/<name>.json`` (cached; treat as read-only)."""
    text = resources.files(__name__).joinpath(f"{name}.json").read_text(encoding="utf-8")
    schema: dict[str, Any] = json.loads(text)
    return schema
