"""Building ModelConfig / TrainConfig from a JSON file plus command-line overrides."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any, TypeVar

from ftgn.errors import ConfigError
from ftgn.modeling.model import TABLE1_ROWS, ModelConfig
from ftgn.modeling.steps import SceneSteps
from ftgn.modeling.train_config import TrainConfig
from ftgn.pipeline.config import from_dict, to_dict

C = TypeVar("C", ModelConfig, TrainConfig)


def read_json(path: Path | None) -> dict[str, Any]:
    """``{"model": {...}, "train": {...}}`` of a config file (either part may be missing)."""
    if path is None:
        return {}
    if not path.is_file():
        raise ConfigError(
            "config file not found"
            if not path.exists()
            else "is a folder; expected a JSON config file",
            path=path,
        )
    try:
        data = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise ConfigError(f"cannot read config ({exc})", path=path) from None
    if not isinstance(data, dict) or set(data) - {"model", "train"}:
        raise ConfigError('expected {"model": {...}, "train": {...}}', path=path)
    return data


def build_configs(
    path: Path | None, *, row: int | None = None, steps: SceneSteps | None = None,
    model: dict[str, Any] | None = None, train: dict[str, Any] | None = None,
) -> tuple[ModelConfig, TrainConfig]:  # fmt: skip
    """The Table 1 preset (``row``), then the data's step counts (``steps``: a model for the cache
    it trains on), then the file, then explicit overrides (None values ignored)."""
    data = read_json(path)
    if row is not None and row not in TABLE1_ROWS:
        raise ConfigError(f"Table 1 has rows {sorted(TABLE1_ROWS)}", field="row")
    base = to_dict(TABLE1_ROWS[row]) if row is not None else {}
    from_data = {} if steps is None else {"obs_steps": steps.obs_steps,
                                          "future_steps": steps.future_steps}  # fmt: skip
    m = {
        **base,
        **from_data,
        **data.get("model", {}),
        **{k: v for k, v in (model or {}).items() if v is not None},
    }
    t = {**data.get("train", {}), **{k: v for k, v in (train or {}).items() if v is not None}}
    return from_dict(ModelConfig, m), from_dict(TrainConfig, t)


def replace(config: C, **changes: Any) -> C:
    """``dataclasses.replace`` with the changes that are not None."""
    return dataclasses.replace(config, **{k: v for k, v in changes.items() if v is not None})
