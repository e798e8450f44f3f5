"""Initialize some of a new model's modules from another checkpoint (FTGN_SPEC §3.4).

The paper trains in two stages: the no-TG variant (Table 1 row 1, the "naive VectorNet") first,
then the full model with every ``vectornet.*`` tensor initialized from it. :func:`plan_init`
checks a source checkpoint against the model to train (every tensor of the named modules present
with its shape, nothing extra: never silently partial) and :meth:`InitPlan.apply` copies them.
The run records :attr:`InitPlan.record` (source path, its sha256, the modules) in its config and
checkpoints, and ``init_report.json`` lists every tensor; a resumed run keeps its checkpoint's
weights and never applies the init again.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
from torch import Tensor, nn

from ftgn.errors import CheckpointError, ConfigError

DEFAULT_MODULES = ("vectornet",)
REPORT_FILE = "init_report.json"
_SHOWN = 6


def file_sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with Path(path).open("rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def parse_modules(text: str) -> tuple[str, ...]:
    """``"vectornet,memory"`` -> ("vectornet", "memory"); empty parts dropped, order kept."""
    modules = tuple(dict.fromkeys(p.strip() for p in text.split(",") if p.strip()))
    if not modules:
        raise ConfigError("no modules given", field="init-modules")
    return modules


def _under(name: str, modules: tuple[str, ...]) -> bool:
    return any(name == m or name.startswith(m + ".") for m in modules)


def _listed(names: list[str]) -> str:
    shown = ", ".join(names[:_SHOWN])
    return shown + (f" and {len(names) - _SHOWN} more" if len(names) > _SHOWN else "")


@dataclass(frozen=True)
class InitPlan:
    """The checked tensors to copy into a model, and what the run records about them."""

    tensors: dict[str, Tensor]
    """Model state-dict name -> the source's tensor (same shape)."""
    record: dict[str, Any]
    """``{"path", "sha256", "modules", "tensors", "parameters", "source_step",
    "source_dataset_version"}``: what config.json and every checkpoint of the run say."""
    untouched: tuple[str, ...]
    """The model's tensors outside the modules (they keep their fresh initialization)."""

    def apply(self, model: nn.Module) -> None:
        """Copy the tensors into ``model`` (in place: an optimizer built on it stays valid)."""
        state = model.state_dict()
        with torch.no_grad():
            for name, tensor in self.tensors.items():
                if state[name].shape != tensor.shape:  # a model other than the planned one
                    raise ConfigError(f"--init-from planned for another model ({name})")
                state[name].copy_(tensor)

    def report(self) -> dict[str, Any]:
        """``init_report.json``: the record, then one entry per tensor."""
        return {
            **self.record,
            "initialized": [{"name": k, "shape": list(v.shape), "numel": v.numel(),
                             "source_norm": float(v.float().norm())}
                            for k, v in self.tensors.items()],
            "untouched": list(self.untouched),
        }  # fmt: skip

    def write_report(self, run_dir: Path) -> Path:
        path = run_dir / REPORT_FILE
        run_dir.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f".{path.name}.tmp")
        tmp.write_text(json.dumps(self.report(), indent=1))
        tmp.replace(path)
        return path

    def summary(self) -> str:
        r = self.record
        return (
            f"initialized {r['tensors']} tensors ({r['parameters']:,} parameters) of "
            f"{', '.join(r['modules'])} from {r['path']} (sha256 {r['sha256'][:12]}, step "
            f"{r['source_step']}); {len(self.untouched)} other tensors keep their fresh init"
        )


def plan_init(
    source: dict[str, Any], path: Path, target: nn.Module, modules: tuple[str, ...]
) -> InitPlan:
    """Check ``source`` (a loaded ftgn checkpoint, written by train or import-official, read
    from ``path``) against ``target`` for ``modules`` (module paths of the model, e.g.
    ``vectornet``): refused unless every tensor of those modules is in the source with its shape
    and the source has none there that the model lacks."""
    known = {name for name, _ in target.named_modules() if name}
    unknown = [m for m in modules if m not in known]
    if unknown:
        top = sorted(name for name, _ in target.named_children())
        raise ConfigError(f"no module {', '.join(unknown)} in the model; its top-level modules "
                          f"are {', '.join(top)}", field="init-modules")  # fmt: skip
    weights = source.get("model")
    if not isinstance(weights, dict):
        raise CheckpointError("not an ftgn checkpoint: it has no 'model'", path=path)
    wanted = {k: v for k, v in target.state_dict().items() if _under(k, modules)}
    missing = [k for k in wanted if k not in weights]
    extra = [k for k in weights if _under(k, modules) and k not in wanted]
    wrong = [
        f"{k} {tuple(weights[k].shape)} (model {tuple(v.shape)})"
        for k, v in wanted.items()
        if k in weights and weights[k].shape != v.shape
    ]
    problems = []
    if missing:
        problems.append(f"{len(missing)} tensor(s) missing: {_listed(missing)}")
    if extra:
        problems.append(f"{len(extra)} tensor(s) the model lacks: {_listed(extra)}")
    if wrong:
        problems.append(f"{len(wrong)} of another shape: {_listed(wrong)}")
    if problems:
        raise CheckpointError(f"cannot initialize {', '.join(modules)} from it: "
                              + "; ".join(problems), path=path)  # fmt: skip
    tensors = {k: weights[k].detach().clone() for k in wanted}
    record = {
        "path": str(path), "sha256": file_sha256(path), "modules": list(modules),
        "tensors": len(tensors), "parameters": sum(t.numel() for t in tensors.values()),
        "source_step": source.get("step"), "source_dataset_version": source.get("dataset_version"),
    }  # fmt: skip
    untouched = tuple(k for k in target.state_dict() if k not in wanted)
    return InitPlan(tensors=tensors, record=record, untouched=untouched)
