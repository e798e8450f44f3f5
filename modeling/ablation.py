"""``ftgn ablate``'s runs: which rows and seeds, where each run lives, resuming, per-scene scores.

Each (row, seed) is one training run in its own folder. A rerun of the same command picks up
where the last one stopped: a finished run is scored again from its saved per-scene values, an
interrupted one resumes from its ``last.pt`` (bit for bit, as ``ftgn train --resume``), and only
the missing ones start. Per-scene metrics of each run are kept (``scores-<version>-val-<n>.npz``,
one file per scored split) so the comparison (:mod:`.intervals`) is recomputed without
evaluating again.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ftgn.errors import ConfigError
from ftgn.modeling.checkpoints import load_checkpoint
from ftgn.modeling.metrics import F64
from ftgn.modeling.model import TABLE1_ROWS, ModelConfig
from ftgn.modeling.train_config import TrainConfig
from ftgn.pipeline.config import to_dict

RESIDUAL = "-residual"
"""Row suffix: the row with ftgn's residual temporal loop (``tg_residual``), e.g. ``7-residual``."""


@dataclass(frozen=True, order=True)
class RowSpec:
    """A Table 1 row, with the paper's temporal loop or ftgn's residual one."""

    row: int
    residual: bool = False

    @property
    def name(self) -> str:
        return f"{self.row}{RESIDUAL if self.residual else ''}"

    def model_overrides(self) -> dict[str, Any]:
        """What the row token adds to the config file's model part."""
        return {"tg_residual": True} if self.residual else {}


def parse_rows(rows: str) -> list[RowSpec]:
    """``--rows 1,7,7-residual`` -> the rows in that order; a usage error for anything else
    (a residual loop needs a temporal graph: not row 1)."""
    wanted: list[RowSpec] = []
    for part in (p.strip() for p in rows.split(",")):
        if not part:
            continue
        base, residual = part.removesuffix(RESIDUAL), part.endswith(RESIDUAL)
        if not base.isdigit() or int(base) not in TABLE1_ROWS:
            raise ConfigError(
                f"row {part!r}; Table 1 has rows {', '.join(map(str, TABLE1_ROWS))}, each "
                f"with a temporal graph also as ROW{RESIDUAL} (e.g. 7{RESIDUAL})",
                field="rows",
            )
        spec = RowSpec(int(base), residual)
        if residual and not TABLE1_ROWS[spec.row].tg:
            raise ConfigError(f"row {part!r}: row {spec.row} has no temporal graph", field="rows")
        if spec in wanted:
            raise ConfigError(f"row {part!r} is given twice", field="rows")
        wanted.append(spec)
    if not wanted:
        raise ConfigError("no rows given", field="rows")
    return wanted


def run_folder(out: Path, spec: RowSpec, seed_index: int, seeds: int) -> Path:
    """``OUT/row-7`` for one seed (as before ``--seeds``), ``OUT/row-7/seed-2`` for several."""
    folder = out / f"row-{spec.name}"
    return folder if seeds == 1 else folder / f"seed-{seed_index}"


def seeded(train_config: TrainConfig, seed_index: int) -> TrainConfig:
    """The run of seed ``seed_index``: the config's seed plus the index (seed 0 is the config)."""
    return dataclasses.replace(train_config, seed=train_config.seed + seed_index)


def run_state(run_dir: Path, model_config: ModelConfig, train_config: TrainConfig) -> str:
    """``"new"``, ``"resume"`` (an unfinished ``last.pt`` of the same configs) or ``"done"``.
    A folder with another run's configs is refused: the comparison would mix two recipes."""
    path = run_dir / "last.pt"
    if not path.is_file():
        return "new"
    ckpt = load_checkpoint(path)
    want_model, want_train = to_dict(model_config), to_dict(train_config)
    saved_train = dict(ckpt["train_config"])
    same = ckpt["model_config"] == want_model and all(
        saved_train.get(k) == v for k, v in want_train.items() if k not in VOLATILE
    )
    if not same:
        raise ConfigError(
            "holds a run of another recipe than this command's; choose another --out, or "
            "replace it with --overwrite",
            path=run_dir,
        )
    finished = (
        int(ckpt["step"]) >= (train_config.max_steps or 2**62)
        or int(ckpt["epoch"]) >= train_config.epochs
    )
    return "done" if finished else "resume"


VOLATILE = ("num_workers", "log_every", "checkpoint_every", "threads")
"""Settings that do not change the trained weights: a run resumes whatever they are."""


def scores_key(params_hash: str, split: str, max_scenes: int | None) -> str:
    """What a run's saved scores are of: its weights, the split, how many scenes, and the ftgn
    version that scored them (a fixed metric is not served stale scores)."""
    import ftgn

    return f"{params_hash}+{ftgn.__version__}:{split}:{max_scenes or 'all'}"


def scores_path(run_dir: Path, key: str) -> Path:
    """Where the scores ``key`` names are kept: one file per scored split and scene count."""
    _, split, count = key.split(":", 2)
    return run_dir / f"scores-{split.replace('/', '-')}-{count}.npz"


def save_scores(run_dir: Path, key: str, ids: list[str], metrics: dict[str, F64]) -> None:
    """The scores :func:`scores_key` ``key`` names, in the run folder (:func:`scores_path`)."""
    path = scores_path(run_dir, key)
    tmp = path.with_name(f".{path.name}.tmp.npz")
    arrays: dict[str, Any] = {f"metric/{k}": v for k, v in metrics.items()}
    np.savez(tmp, key=np.array(key), scene_ids=np.array(ids), **arrays)
    tmp.replace(path)


def load_scores(run_dir: Path, key: str) -> tuple[list[str], dict[str, F64]] | None:
    """The saved scores ``key`` names, or None (none saved, or of other weights or scenes)."""
    path = scores_path(run_dir, key)
    if not path.is_file():
        return None
    with np.load(path) as data:
        if str(data["key"]) != key:
            return None
        ids = [str(s) for s in data["scene_ids"]]
        metrics = {
            k.removeprefix("metric/"): data[k] for k in data.files if k.startswith("metric/")
        }
    return ids, metrics
