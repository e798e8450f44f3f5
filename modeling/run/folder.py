"""The run folder: what a run writes into it, and the rule that no run is lost silently."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from ftgn.errors import ConfigError
from ftgn.modeling.distributed import DistInfo, any_rank
from ftgn.modeling.init_from import REPORT_FILE
from ftgn.modeling.run.log import HASHES, METRICS, TB_EVENTS

RUN_FILES = (
    "last.pt", "config.json", "history.json", "epoch-*.pt", METRICS, HASHES, TB_EVENTS, REPORT_FILE,
)  # fmt: skip
"""What :func:`~ftgn.modeling.train.train` writes into a run folder (patterns of
:func:`previous_run`)."""


def previous_run(run_dir: Path) -> list[Path]:
    """The files of an earlier run in ``run_dir`` (none when it is new or empty)."""
    if not run_dir.is_dir():
        return []
    return sorted({p for pattern in RUN_FILES for p in run_dir.glob(pattern) if p.is_file()})


def claim_run_dir(run_dir: Path, info: DistInfo, *, resuming: bool, overwrite: bool) -> None:
    """Never lose a run silently: a run folder holding an earlier run is refused unless this
    run resumes (it continues what is there) or ``overwrite`` is set (then the earlier run's
    files go first, so no stale epoch checkpoint or history stays behind). Rank 0 decides, and
    every rank refuses alike (or the others would wait for it forever)."""
    if run_dir.exists() and not run_dir.is_dir():
        raise ConfigError("is a file; expected a folder for the run", path=run_dir)
    found = previous_run(run_dir) if info.is_main else []
    if any_rank(bool(found) and not resuming and not overwrite, info):
        names = ", ".join(p.name for p in found[:6]) or "its files"
        last = run_dir / "last.pt"
        if last.is_file():
            raise ConfigError(f"holds a run already ({names}); continue it with --resume {last}, "
                              "or replace it with --overwrite", path=run_dir)  # fmt: skip
        raise ConfigError(f"holds a run that saved no checkpoint ({names}): nothing to resume; "
                          "replace it with --overwrite", path=run_dir)  # fmt: skip
    if overwrite and not resuming:
        for path in found:
            path.unlink()


def read_run_config(run_dir: Path) -> dict[str, Any]:
    """``RUN/config.json`` (both configs, the dataset version, the cache and the threads)."""
    path = run_dir / "config.json"
    if not path.is_file():
        raise ConfigError("not a run folder: it has no config.json", path=run_dir)
    try:
        config: dict[str, Any] = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise ConfigError(f"config.json is not JSON ({exc.msg})", path=path) from None
    return config
