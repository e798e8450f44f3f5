"""Argoverse 2 single-agent motion-forecasting challenge submission (parquet), written and read.

Layout, as ``av2.datasets.motion_forecasting.eval.submission.ChallengeSubmission`` reads it (read
to understand, not copied): one parquet table, one row per predicted trajectory, columns

- ``scenario_id`` (string), ``track_id`` (string): the scenario and its focal track;
- ``probability`` (float64): the trajectory's probability; a scenario's probabilities sum to 1;
- ``predicted_trajectory_x``, ``predicted_trajectory_y`` (list<float64>, 60 values each): the
  city-frame positions (m) of the 60 future steps.

Rows: scenarios in mapping order; within a scenario, trajectories by descending probability
(stable), which is the order ``from_parquet`` sorts them into, so a file reads back as written.
Probabilities are renormalized to sum to 1 before writing (the reader refuses other sums). The
file is written to a temporary sibling and renamed into place: a crash leaves no partial file.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import pyarrow as pa
import pyarrow.parquet as pq

from ftgn.atomic import write_file_atomic
from ftgn.errors import DataError
from ftgn.pipeline.config import AV2_FUTURE_STEPS

F64 = npt.NDArray[np.float64]

COLUMNS: tuple[str, ...] = (
    "scenario_id", "track_id", "probability", "predicted_trajectory_x", "predicted_trajectory_y",
)  # fmt: skip
FUTURE_STEPS = AV2_FUTURE_STEPS
"""Points per trajectory: the challenge's 6 s at 10 Hz."""

_SCHEMA = pa.schema([
    ("scenario_id", pa.string()), ("track_id", pa.string()), ("probability", pa.float64()),
    ("predicted_trajectory_x", pa.list_(pa.float64())),
    ("predicted_trajectory_y", pa.list_(pa.float64())),
])  # fmt: skip


class SubmissionError(DataError, ValueError):
    """Predictions the AV2 submission cannot hold (shape, probabilities): one line, exit 1."""


def _table(
    trajectories: Mapping[str, Any], probabilities: Mapping[str, Any],
    track_ids: Mapping[str, str], future_steps: int,
) -> pa.Table:  # fmt: skip
    if not trajectories:
        raise SubmissionError("no trajectories to write")
    cols: dict[str, list[Any]] = {c: [] for c in COLUMNS}
    for sid, value in trajectories.items():
        traj = np.asarray(value, np.float64)
        if traj.ndim != 3 or traj.shape[1:] != (future_steps, 2) or traj.shape[0] < 1:
            raise SubmissionError(
                f"scenario {sid!r}: trajectories must be (K >= 1, {future_steps}, 2), got "
                f"{traj.shape}"
            )
        if sid not in probabilities or sid not in track_ids:
            raise SubmissionError(f"scenario {sid!r}: no probabilities or focal track id")
        p = np.asarray(probabilities[sid], np.float64)
        if p.shape != traj.shape[:1] or not np.isfinite(p).all() or (p < 0).any() or p.sum() <= 0:
            raise SubmissionError(
                f"scenario {sid!r}: probabilities must be {traj.shape[:1]} finite, >= 0, with a "
                f"positive sum; got {p.tolist()}"
            )
        p = p / p.sum()
        order = np.argsort(-p, kind="stable")
        k = len(order)
        cols["scenario_id"] += [str(sid)] * k
        cols["track_id"] += [str(track_ids[sid])] * k
        cols["probability"] += p[order].tolist()
        cols["predicted_trajectory_x"] += traj[order, :, 0].tolist()
        cols["predicted_trajectory_y"] += traj[order, :, 1].tolist()
    return pa.table(cols, schema=_SCHEMA)


def write_av2_submission(
    path: str | os.PathLike[str],
    trajectories: Mapping[str, Any],
    probabilities: Mapping[str, Any],
    track_ids: Mapping[str, str],
    *,
    future_steps: int = FUTURE_STEPS,
) -> Path:
    """Write the submission parquet at ``path``; return it.

    ``trajectories[scenario_id]`` is (K, 60, 2) in the **city** frame, ``probabilities[...]``
    (K,) (any non-negative scale; normalized here), ``track_ids[...]`` the focal track id.
    """
    table = _table(trajectories, probabilities, track_ids, future_steps)
    final = Path(path)
    final.parent.mkdir(parents=True, exist_ok=True)
    return write_file_atomic(final, lambda tmp: pq.write_table(table, tmp))


def read_av2_submission(
    path: str | os.PathLike[str],
) -> tuple[dict[str, F64], dict[str, F64], dict[str, str]]:
    """Read a submission back: ({scenario_id: (K, T, 2)}, {scenario_id: (K,)},
    {scenario_id: track_id}), scenarios in file order, trajectories in row order."""
    table = pq.read_table(path, columns=list(COLUMNS)).to_pydict()
    trajs: dict[str, list[F64]] = {}
    probs: dict[str, list[float]] = {}
    tracks: dict[str, str] = {}
    for sid, tid, p, xs, ys in zip(*(table[c] for c in COLUMNS), strict=True):
        if tracks.setdefault(sid, tid) != tid:
            raise SubmissionError(f"{path}: scenario {sid!r} has two track ids")
        trajs.setdefault(sid, []).append(np.stack([xs, ys], axis=1).astype(np.float64))
        probs.setdefault(sid, []).append(float(p))
    return (
        {s: np.stack(v) for s, v in trajs.items()},
        {s: np.array(v, np.float64) for s, v in probs.items()},
        tracks,
    )
