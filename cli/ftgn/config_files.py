"""Building ModelConfig / TrainConfig from a JSON file plus command-line overrides."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any, TypeVar

from ftgn.errors import CheckpointError, ConfigError
from ftgn.modeling.checkpoints import checkpoint_field
from ftgn.modeling.model import TABLE1_ROWS, ModelConfig
from ftgn.modeling.steps import SceneSteps
from ftgn.modeling.train_config import RESUME_MAY_CHANGE, TrainConfig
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


def row_switches(row: int) -> dict[str, Any]:
    """What ``--row`` sets: the switches in which the Table 1 presets differ."""
    presets = [to_dict(c) for c in TABLE1_ROWS.values()]
    varying = {k for k in presets[0] if len({repr(p[k]) for p in presets}) > 1}
    return {k: v for k, v in to_dict(TABLE1_ROWS[row]).items() if k in varying}


def resume_configs(
    ckpt: dict[str, Any], *, path: Path, model: dict[str, Any], train: dict[str, Any],
) -> tuple[ModelConfig, TrainConfig]:  # fmt: skip
    """The configs a resumed run goes on with: the checkpoint's, with the settings that may
    change on resume (:data:`~ftgn.modeling.train_config.RESUME_MAY_CHANGE`) where the command
    line gives them. ``model`` and ``train``: the fields the command line (options and config
    file) sets; a model field or a recipe setting that contradicts the checkpoint is a usage
    error (a resumed run is the run it was)."""
    saved_model = dict(checkpoint_field(ckpt, "model_config"))
    if "optimizer" not in ckpt:  # ftgn import-official: weights only
        raise CheckpointError("holds weights only (ftgn import-official): it starts a new run "
                              "with --init-from, and is not resumed", path=path)  # fmt: skip
    saved_train = dict(checkpoint_field(ckpt, "train_config"))
    for part, given, saved, may_change in (("model", model, saved_model, ()),
                                           ("recipe", train, saved_train, RESUME_MAY_CHANGE)):  # fmt: skip
        clash = [f"{k} {v!r} (checkpoint: {saved.get(k)!r})" for k, v in given.items()
                 if v is not None and k not in may_change and _differs(saved.get(k), v)]  # fmt: skip
        if clash:
            rule = f"; only {', '.join(may_change)} may change" if may_change else ""
            raise ConfigError(f"a resumed run keeps its checkpoint's {part}; asked for "
                              + ", ".join(clash) + rule, path=path)  # fmt: skip
    changed = {k: v for k, v in train.items() if v is not None and k in RESUME_MAY_CHANGE}
    return from_dict(ModelConfig, saved_model), from_dict(TrainConfig, {**saved_train, **changed})


def _differs(saved: Any, given: Any) -> bool:
    """JSON round trips turn tuples into lists: compare the two as lists."""

    def norm(v: Any) -> Any:
        return list(v) if isinstance(v, tuple | list) else v

    return bool(norm(saved) != norm(given))
