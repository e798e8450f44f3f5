"""What a folder of runs holds (``ftgn runs``): one summary per run folder, read from its
``config.json`` and ``metrics.jsonl`` (or ``history.json`` of older runs), without torch."""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from ftgn.modeling.model import TABLE1_ROWS
from ftgn.modeling.run.log import METRICS, read_jsonl
from ftgn.modeling.train_config import RESUME_MAY_CHANGE

ROW_FLAGS = ("tg", "seq_memory", "scene_memory", "goal_pred", "goal_loss")
"""The components that tell Table 1's rows apart."""


@dataclass(frozen=True, kw_only=True)
class RunSummary:
    path: Path
    row: str
    """Table 1 row of the model's components (``+res``: with ``tg_residual``), or ``custom``."""
    config_hash: str
    """Hash of the model config and the recipe (the train config without its stopping, worker,
    logging and checkpoint settings, which never change what a step computes)."""
    dataset_version: str
    steps: int
    best_min_fde: float | None
    best_step: int | None
    hidden: int | None = None
    lr: float | None = None
    batch_size: int | None = None
    precision: str = "fp32"
    date: str = ""
    """When the run last wrote its log (UTC, minutes)."""


def table1_row(model: dict[str, Any]) -> str:
    for row, cfg in TABLE1_ROWS.items():
        if all(model.get(f) == getattr(cfg, f) for f in ROW_FLAGS):
            return f"{row}+res" if model.get("tg_residual") else str(row)
    return "custom"


def recipe_hash(config: dict[str, Any]) -> str:
    """sha256 of the canonical JSON of the model config and the recipe (12 hex digits shown)."""
    train = {k: v for k, v in config.get("train", {}).items() if k not in RESUME_MAY_CHANGE}
    payload = {"model": config.get("model", {}), "train": train}
    text = json.dumps(payload, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()


def summarize(run_dir: Path) -> RunSummary:
    config = json.loads((run_dir / "config.json").read_text())
    records = read_jsonl(run_dir / METRICS)
    steps = max((int(r["step"]) for r in records if r.get("kind") == "train"), default=0)
    vals = [r for r in records if r.get("kind") == "val"]
    if not records and (run_dir / "history.json").is_file():  # a run of before metrics.jsonl
        vals = json.loads((run_dir / "history.json").read_text())
        steps = max((int(v["step"]) for v in vals), default=0)
    best = min(vals, key=lambda v: float(v["minFDE"]), default=None)
    model, train = config.get("model", {}), config.get("train", {})
    log = run_dir / METRICS if (run_dir / METRICS).is_file() else run_dir / "config.json"
    when = datetime.fromtimestamp(log.stat().st_mtime, UTC).strftime("%m-%d %H:%M")
    return RunSummary(
        hidden=model.get("hidden"), lr=train.get("lr"), batch_size=train.get("batch_size"),
        precision=str(train.get("precision", "fp32")), date=when,
        path=run_dir, row=table1_row(config.get("model", {})), config_hash=recipe_hash(config),
        dataset_version=str(config.get("dataset_version", "")), steps=steps,
        best_min_fde=None if best is None else float(best["minFDE"]),
        best_step=None if best is None else int(best["step"]),
    )  # fmt: skip


def find_runs(folder: Path) -> list[RunSummary]:
    """``folder`` itself when it is a run, and every run folder below it, sorted by path."""
    found = sorted({p.parent for p in folder.rglob("config.json")} | (
        {folder} if (folder / "config.json").is_file() else set()))  # fmt: skip
    return [summarize(p) for p in found if (p / "last.pt").exists() or (p / METRICS).exists()]
