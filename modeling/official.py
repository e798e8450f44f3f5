"""Official FTGN weights (gorkaydemir/FTGN ``epochN.pt``) as an ftgn model state dict.

The official modules map onto ftgn's one to one with the same shapes (164 tensors, 1,859,587
parameters for the full model); only the names differ. The mapping is by name, through the
explicit rules of :data:`PREFIX_RULES` and :data:`LEAF_RENAMES`, never by shape or order (the two
codes register their modules in different orders, and many tensors share a shape). A file that
does not map completely onto the model is refused, naming the keys that do not fit.

The official trainer saves ``{"epoch", "state_dict", "optimizer", "scheduler"}`` with the model
unwrapped from DDP (``model.module.state_dict()``); files saved from the DDP wrapper itself carry a
``module.`` prefix on every key, and the pretrained "naive VectorNet" is a bare state dict. All
three are read, with ``weights_only=True``: loading never runs code.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from torch import Tensor

import ftgn
from ftgn.errors import CheckpointError, ConfigError
from ftgn.modeling.checkpoints import CHECKPOINT_FORMAT, load_tensors
from ftgn.modeling.init_from import file_sha256
from ftgn.modeling.model import ModelConfig, build_model
from ftgn.pipeline.config import to_dict

PREFIX_RULES: tuple[tuple[str, str], ...] = (
    (r"vectornet\.sub_graph", "vectornet.subgraph"),
    (r"vectornet\.global_graph\.global_graph", "vectornet.global_graph.heads.0"),
    (r"vectornet\.global_graph\.global_graph2", "vectornet.global_graph.heads.1"),
    (r"temporal_graph\.global_graph", "temporal.attn.heads.0"),
    (r"temporal_graph\.global_graph2", "temporal.attn.heads.1"),
    (r"time_fuser\.agent_layer", "temporal.time_fuser"),
    (r"time_fuser\.time_encoder\.w", "temporal.time_encode.linear"),
    (r"sequential_encoder", "temporal.seq_gru"),
    (r"sequential_memory_encoder", "temporal.scene_gru"),
    (r"graph_memory_encoder\.layer_0", "memory.g0"),
    (r"graph_memory_encoder\.layers\.(\d+)", r"memory.layers.\1.attn"),
    (r"graph_memory_encoder\.layers_2\.(\d+)", r"memory.layers.\1.norm"),
    (r"agent_feature_enhancer\.agent_map_cross_attention", "context.lane_attn"),
    (r"agent_feature_enhancer\.agent_scene_cross_attention", "context.scene_attn"),
    (r"feature_fuser", "context.fuser"),
    (r"map_decoder", "context.map_decoder"),
    (r"prediction_heads\.endpoint_proposer_map", "head.map_proposer"),
    (r"prediction_heads\.endpoint_proposer_agent", "head.agent_proposer"),
    (r"prediction_heads\.endpoint_proposal_decoder\.agent_decoder", "head.point_feature.agent_decoder"),  # noqa: E501
    (r"prediction_heads\.endpoint_proposal_decoder\.layers", "head.point_feature.point_layers"),
    (r"prediction_heads\.endpoint_scene_cross_attention", "head.point_feature.goal_attn"),
    (r"prediction_heads\.endpoint_decoder", "head.point_feature.decoder"),
    (r"prediction_heads\.scorer", "head.scorer"),
    (r"prediction_heads\.refiner", "head.refiner"),
    (r"prediction_heads\.traj_regressor", "head.completion"),
)  # fmt: skip
"""Official module path (a regex matched from the start of a key up to a ``.``) -> ftgn's.
Each official key matches at most one rule (the ``.`` after the prefix keeps ``global_graph``
from matching ``global_graph2``)."""

LEAF_RENAMES: dict[str, str] = {"layer_norm": "norm", "fc": "out"}
"""Renamed path components below a rule's prefix: MLP_vectornet's ``layer_norm`` is
:class:`~ftgn.modeling.model.layers.MLPBlock`'s ``norm``, DecoderResCat's ``fc`` is
:class:`~ftgn.modeling.model.layers.ResCatDecoder`'s ``out``."""

OFFICIAL_DATASET = "official-ftgn"
"""The dataset version of an imported checkpoint unless one is given: the official code's own
preprocessing, which is no ftgn cache version (eval and predict then need
``--allow-other-version``)."""

_RULES = tuple((re.compile(p + r"\."), r) for p, r in PREFIX_RULES)
_SHOWN = 6
"""Keys named in an error message before "and N more"."""


def ftgn_name(official: str) -> str | None:
    """The ftgn name of an official state-dict key, or None when no rule covers it."""
    hits = [(m, r) for rule, r in _RULES if (m := rule.match(official))]
    if len(hits) != 1:
        return None
    match, replacement = hits[0]
    rest = [LEAF_RENAMES.get(part, part) for part in official[match.end() :].split(".")]
    return ".".join([match.expand(replacement), *rest])


def official_name(name: str) -> str | None:
    """The inverse of :func:`ftgn_name`: the official key of an ftgn state-dict key (used to
    write official-named files in tests, and to name missing keys in the official naming)."""
    inverse = {v: k for k, v in LEAF_RENAMES.items()}
    hits = []
    for pattern, replacement in PREFIX_RULES:
        target = re.escape(replacement).replace(re.escape(r"\1"), r"(\d+)") + r"\."
        if m := re.match(target, name):
            source = pattern.replace(r"(\d+)", m.group(1) if m.groups() else "")
            hits.append((source.replace("\\", ""), name[m.end() :]))
    if len(hits) != 1:
        return None
    prefix, rest = hits[0]
    return ".".join([prefix, *(inverse.get(part, part) for part in rest.split("."))])


@dataclass(frozen=True)
class OfficialWeights:
    """An official file's model weights, renamed to ftgn's names."""

    state_dict: dict[str, Tensor]
    epoch: int | None
    """The official trainer's epoch, when the file says."""
    stripped_prefix: bool
    """Whether the keys carried DDP's ``module.`` prefix."""


def read_official(path: Path) -> tuple[dict[str, Tensor], int | None, bool]:
    """The model state dict of an official file (``state_dict`` of a training checkpoint, or a
    bare state dict), its epoch, and whether a ``module.`` prefix was stripped."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError("checkpoint not found" if not path.exists() else "is a folder",
                          path=path)  # fmt: skip
    data = load_tensors(path, kind="an official FTGN checkpoint",
                        expected="an official FTGN checkpoint")  # fmt: skip
    epoch = None
    if isinstance(data, dict) and data.get("format") == CHECKPOINT_FORMAT:
        raise CheckpointError("is an ftgn checkpoint already: use it as it is", path=path)
    if isinstance(data, dict) and isinstance(data.get("state_dict"), dict):
        epoch = data.get("epoch") if isinstance(data.get("epoch"), int) else None
        data = data["state_dict"]
    if not isinstance(data, dict) or not data:
        raise CheckpointError("holds no state dict (expected {'state_dict': ...} or one)",
                              path=path)  # fmt: skip
    if not all(isinstance(k, str) and isinstance(v, Tensor) for k, v in data.items()):
        raise CheckpointError("not a state dict: not every entry is a named tensor", path=path)
    stripped = all(k.startswith("module.") for k in data)
    if stripped:
        data = {k.removeprefix("module."): v for k, v in data.items()}
    return data, epoch, stripped


def _listed(names: list[str]) -> str:
    shown = ", ".join(names[:_SHOWN])
    return shown + (f" and {len(names) - _SHOWN} more" if len(names) > _SHOWN else "")


def convert(official: dict[str, Tensor], target: dict[str, Tensor]) -> dict[str, Tensor]:
    """``official`` renamed onto the keys of ``target`` (a model's state dict): every official
    key must map to a target key of the same shape, and every target key must be mapped."""
    renamed: dict[str, Tensor] = {}
    unmatched: list[str] = []
    for key, tensor in official.items():
        name = ftgn_name(key)
        if name is None or name not in target or name in renamed:
            unmatched.append(key)
        else:
            renamed[name] = tensor
    missing = [official_name(k) or k for k in target if k not in renamed]
    problems = []
    if unmatched:
        problems.append(f"{len(unmatched)} key(s) that match no tensor of ftgn's model: "
                        f"{_listed(unmatched)}")  # fmt: skip
    if missing:
        problems.append(f"{len(missing)} tensor(s) of the model missing: {_listed(missing)}")
    wrong = [f"{official_name(k) or k} {tuple(v.shape)} (ftgn {tuple(target[k].shape)})"
             for k, v in renamed.items() if v.shape != target[k].shape]  # fmt: skip
    if wrong:
        problems.append(f"{len(wrong)} tensor(s) of another shape: {_listed(wrong)}")
    if problems:
        raise CheckpointError("does not map completely onto ftgn's model: " + "; ".join(problems))
    return {k: renamed[k].detach().clone().to(target[k].dtype) for k in target}


def load_official(path: Path, target: dict[str, Tensor]) -> OfficialWeights:
    """:func:`read_official` then :func:`convert`; errors name ``path``."""
    official, epoch, stripped = read_official(path)
    try:
        state = convert(official, target)
    except CheckpointError as exc:
        raise CheckpointError(exc.reason, path=path) from None
    return OfficialWeights(state_dict=state, epoch=epoch, stripped_prefix=stripped)


def official_payload(state_dict: dict[str, Any], *, module_prefix: bool) -> dict[str, Any]:
    """An ftgn state dict renamed to the official names (``module.``-prefixed when asked): what
    the official trainer would have saved. For tests and interchange; raises on a key that has
    no official name."""
    out = {}
    for key, tensor in state_dict.items():
        name = official_name(key)
        if name is None:
            raise CheckpointError(f"no official name for {key}")
        out[("module." if module_prefix else "") + name] = tensor
    return out


def imported_checkpoint(
    path: Path, model_config: ModelConfig, *, dataset_version: str = OFFICIAL_DATASET
) -> dict[str, Any]:
    """An ftgn checkpoint (the fields :mod:`.checkpoints` reads) holding the weights of the
    official file ``path`` in a model of ``model_config``; ``source`` says where they came from.
    It is not resumable (no optimizer or loader state): eval, predict, render, info and
    ``train --init-from`` read it."""
    weights = load_official(path, build_model(model_config).state_dict())
    return {
        "format": CHECKPOINT_FORMAT, "ftgn_version": ftgn.__version__,
        "model_config": to_dict(model_config), "epoch": weights.epoch or 0, "step": 0,
        "dataset_version": dataset_version, "history": [], "model": weights.state_dict,
        "source": {"kind": "official-ftgn", "file": str(path), "sha256": file_sha256(path),
                   "epoch": weights.epoch, "module_prefix": weights.stripped_prefix},
    }  # fmt: skip
