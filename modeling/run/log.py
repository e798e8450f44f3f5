"""What a run writes as it goes: ``metrics.jsonl``, ``hashes.jsonl`` and TensorBoard events.

- ``metrics.jsonl``: one record per optimizer step (``"kind": "train"``: the loss terms, the lr,
  scenes/s) and one per validation (``"kind": "val"``: its metrics), flushed as written, so a run
  can be watched (``tail -f``, ``ftgn plot``) while it trains.
- ``hashes.jsonl``: per step the digest of every tensor of the model's state dict (a list, in its
  order), their combined hash and the running data-order hash (:mod:`.hashes`), what
  ``ftgn repro`` compares.
- TensorBoard event files in the run folder when ``tensorboard`` is installed
  (``ftgn[tensorboard]``).

Resuming from a checkpoint of step S keeps the records up to S and drops any later ones (a run
that went on after its last checkpoint and was cut off), so the files hold each step once.
"""

from __future__ import annotations

import importlib.util
import json
import os
from pathlib import Path
from typing import IO, Any

METRICS = "metrics.jsonl"
HASHES = "hashes.jsonl"
TB_EVENTS = "events.out.tfevents.*"


def tensorboard_available() -> bool:
    return importlib.util.find_spec("tensorboard") is not None


def read_jsonl(path: Path) -> list[dict[str, Any]]:
    """The records of a JSONL file; a torn last line (a run killed mid-write) is skipped."""
    if not path.is_file():
        return []
    out = []
    for line in path.read_text().splitlines():
        try:
            record = json.loads(line)
        except json.JSONDecodeError:
            continue
        if isinstance(record, dict):
            out.append(record)
    return out


class JsonlLog:
    """An append-only JSONL file of step records, truncated to ``keep_through`` when opened."""

    def __init__(self, path: Path, keep_through: int | None) -> None:
        kept = [] if keep_through is None else read_jsonl(path)
        kept = [r for r in kept if int(r.get("step", 0)) <= (keep_through or 0)]
        tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
        tmp.write_text("".join(json.dumps(r) + "\n" for r in kept))
        os.replace(tmp, path)
        self._fh: IO[str] = open(path, "a")  # noqa: SIM115  # held for the run, closed in close()

    def write(self, record: dict[str, Any]) -> None:
        self._fh.write(json.dumps(record) + "\n")
        self._fh.flush()

    def close(self) -> None:
        self._fh.close()


class RunLog:
    """The run's logs (rank 0 only: ``enabled=False`` writes nothing)."""

    def __init__(self, run_dir: Path, *, resume_step: int | None, enabled: bool = True) -> None:
        self.enabled = enabled
        if not enabled:
            return
        run_dir.mkdir(parents=True, exist_ok=True)
        self.metrics = JsonlLog(run_dir / METRICS, resume_step)
        self.hashes = JsonlLog(run_dir / HASHES, resume_step)
        self.tb: Any = None
        if tensorboard_available():
            from torch.utils.tensorboard import SummaryWriter

            # purge_step: TensorBoard drops events of earlier files from there on (a resume)
            purge = None if resume_step is None else resume_step + 1
            self.tb = SummaryWriter(log_dir=str(run_dir), purge_step=purge)

    def step(
        self, *, step: int, epoch: int, lr: float, losses: dict[str, float], scenes_per_s: float,
        params: str, data_order: str, tensors: list[str],
    ) -> None:  # fmt: skip
        if not self.enabled:
            return
        self.metrics.write({"kind": "train", "step": step, "epoch": epoch, "lr": lr,
                            "scenes_per_s": scenes_per_s,
                            **{f"loss/{k}": v for k, v in losses.items()}})  # fmt: skip
        self.hashes.write({"step": step, "params": params, "data_order": data_order,
                           "tensors": tensors})  # fmt: skip
        if self.tb is not None:
            for k, v in losses.items():
                self.tb.add_scalar(f"train/loss_{k}", v, step)
            self.tb.add_scalar("train/lr", lr, step)
            self.tb.add_scalar("train/scenes_per_s", scenes_per_s, step)

    def validation(self, *, step: int, epoch: int, metrics: dict[str, float]) -> None:
        if not self.enabled:
            return
        self.metrics.write({"kind": "val", "step": step, "epoch": epoch, **metrics})
        if self.tb is not None:
            for k, v in metrics.items():
                self.tb.add_scalar(f"val/{k}", v, step)
            self.tb.flush()

    def close(self) -> None:
        if not self.enabled:
            return
        self.metrics.close()
        self.hashes.close()
        if self.tb is not None:
            self.tb.close()
