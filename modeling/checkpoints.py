"""Checkpoints that describe themselves, and the one rule for using one with a cache.

A checkpoint (written by :mod:`.train`) is a dict of tensors and plain data: ``format``,
``ftgn_version``, ``model_config`` and ``train_config`` (as dicts), ``epoch``, ``step``,
``data_state`` (the loader's position), ``dataset_version`` (the cache's version id), ``history``
(validation metrics), ``model`` and ``optimizer`` (state dicts), ``params_hash`` and
``data_order_hash`` (:mod:`.hashes`: what ``ftgn repro`` checks a replay against).

Dataset versions: a checkpoint is used with a cache of the version it was trained on. Every
command that pairs the two (train's resume, eval, predict, render) asks
:func:`check_dataset_version`, which refuses another version unless ``allow_other_version``
(``--allow-other-version``) is set.
"""

from __future__ import annotations

import os
import warnings
from pathlib import Path
from typing import Any

import torch

from ftgn.errors import CheckpointError, ConfigError, VersionMismatchError
from ftgn.modeling.model import FTGN, ModelConfig, build_model
from ftgn.pipeline.cache.read.split_reader import CacheSplit
from ftgn.pipeline.config import from_dict

CHECKPOINT_FORMAT = "ftgn-checkpoint"


def save_checkpoint(path: Path, payload: dict[str, Any]) -> None:
    """Write atomically: a crash never leaves a half checkpoint under the final name."""
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    torch.save(payload, tmp)
    os.replace(tmp, path)


def load_tensors(path: Path, *, kind: str, expected: str) -> Any:
    """``torch.load`` of tensors and plain data only (``weights_only``), for any checkpoint file
    (ftgn's, the official code's): an empty or unloadable file is a one-line CheckpointError
    naming ``kind`` / ``expected``, never torch's advice to load it unsafely."""
    if path.stat().st_size == 0:
        raise CheckpointError(f"empty file; expected {expected}", path=path)
    try:
        with warnings.catch_warnings():  # torch warns about pickle protocols of foreign files
            warnings.simplefilter("ignore")
            return torch.load(path, map_location="cpu", weights_only=True)
    except Exception:
        raise CheckpointError(
            f"not {kind}, or a corrupt or truncated one: it does not load as tensors and plain "
            "data (ftgn loads nothing else, so that a file never runs code)",
            path=path,
        ) from None


def load_checkpoint(path: Path) -> dict[str, Any]:
    """Tensors and plain data only (``weights_only``): loading never executes code. A file that
    holds anything else is refused as not a checkpoint of ftgn's, in ftgn's own words: torch's
    advice to retry with ``weights_only=False`` is unsafe for a file of unknown origin."""
    path = Path(path)
    if not path.exists():
        raise ConfigError("checkpoint not found", path=path)
    if path.is_dir():
        raise ConfigError("is a folder; expected a checkpoint file (.pt)", path=path)
    ckpt = load_tensors(
        path, kind="an ftgn checkpoint", expected="a checkpoint written by ftgn train"
    )
    if not isinstance(ckpt, dict):
        raise CheckpointError(f"not an ftgn checkpoint (a {type(ckpt).__name__})", path=path)
    return ckpt


def checkpoint_field(ckpt: dict[str, Any], key: str) -> Any:
    """``ckpt[key]``, or a :class:`CheckpointError` that names what is missing."""
    if key not in ckpt:
        raise CheckpointError(f"not an ftgn checkpoint: it has no {key!r}")
    return ckpt[key]


def model_from_checkpoint(ckpt: dict[str, Any]) -> FTGN:
    """The model of ``ckpt``: built from its config, holding its weights (CPU, training mode)."""
    try:
        model = build_model(from_dict(ModelConfig, checkpoint_field(ckpt, "model_config")))
        state = checkpoint_field(ckpt, "model")
        floats = [v.dtype for v in state.values() if v.is_floating_point()]
        if floats:  # the weights' own float type (an fp64 run is evaluated in float64)
            model = model.to(dtype=floats[0])
        model.load_state_dict(state)
    except ConfigError as exc:  # the checkpoint's config, not the command line, is wrong: exit 1
        raise CheckpointError(f"its model config is invalid ({exc})") from None
    except (RuntimeError, TypeError, ValueError) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise CheckpointError(f"its weights do not fit its model config ({first})") from None
    return model


def check_dataset_version(
    ckpt: dict[str, Any], cache: CacheSplit, *, allow_other_version: bool
) -> bool:
    """True when ``cache`` is the version ``ckpt`` was trained on; False when it is another and
    ``allow_other_version`` is set; otherwise a :class:`VersionMismatchError`."""
    trained_on = str(checkpoint_field(ckpt, "dataset_version"))
    if trained_on == cache.version_id:
        return True
    if allow_other_version:
        return False
    raise VersionMismatchError(
        f"checkpoint was trained on dataset version {trained_on[:16]}, the cache is "
        f"{cache.version_id[:16]}; {_matching_version(cache, trained_on)}",
        path=cache.root,
    )


def _matching_version(cache: CacheSplit, trained_on: str) -> str:
    """What to pass instead: the trained-on version's folder beside the opened one, where the
    cache root holds it; else --allow-other-version."""
    root = str(cache.root)
    if "://" not in root:
        folder = Path(root).parent / f"v-{trained_on[:16]}"
        if (folder / "manifest.json").is_file():
            return f"that version is {folder}: pass --cache {folder}"
    return "pass --allow-other-version to use it anyway"
