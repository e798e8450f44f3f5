"""Building ModelConfig / TrainConfig from a JSON file plus command-line overrides."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

from ftgn.errors import ConfigError
from ftgn.modeling.model import TABLE1_ROWS, ModelConfig
from ftgn.modeling.train import TrainConfig
from ftgn.pipeline.config import from_dict, to_dict


def read_json(path: Path | None) -> dict[str, Any]:
    if path is None:
        return {}
    try:
        data = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise ConfigError(f"cannot read config ({exc})", path=path) from None
    if not isinstance(data, dict) or set(data) - {"model", "train"}:
        raise ConfigError('expected {"model": {...}, "train": {...}}', path=path)
    return data


def build_configs(
    path: Path | None, *, row: int | None = None, model: dict[str, Any] | None = None,
    train: dict[str, Any] | None = None,
) -> tuple[ModelConfig, TrainConfig]:  # fmt: skip
    """File, then the Table 1 preset (``row``), then explicit overrides (None values ignored)."""
    data = read_json(path)
    if row is not None and row not in TABLE1_ROWS:
        raise ConfigError(f"Table 1 has rows {sorted(TABLE1_ROWS)}", field="row")
    base = to_dict(TABLE1_ROWS[row]) if row is not None else {}
    m = {
        **base,
        **data.get("model", {}),
        **{k: v for k, v in (model or {}).items() if v is not None},
    }
    t = {**data.get("train", {}), **{k: v for k, v in (train or {}).items() if v is not None}}
    return from_dict(ModelConfig, m), from_dict(TrainConfig, t)


def replace(config: Any, **changes: Any) -> Any:
    return dataclasses.replace(config, **{k: v for k, v in changes.items() if v is not None})
