"""Argoverse 1 forecasting-competition submission file (h5), written and read back.

Layout, as argoverse-api's ``argoverse/evaluation/competition_util.py::generate_forecasting_h5``
writes it (read, not copied):

- one file ``<output_dir>/<filename>.h5`` holding one dataset, ``"argoverse_forecasting"``;
- the dataset is a 2-D **float64** array (the rows are built with ``np.array`` from a Python int
  seq id and ``np.float32`` coordinates, which promotes to float64), gzip level 9, h5py's automatic
  chunking, no other filters or attributes;
- one row per predicted point: ``[seq_id, x, y]``, or ``[seq_id, x, y, prob]`` when probabilities
  are given (4 columns, the trajectory's probability repeated on each of its 30 rows);
- ``x, y`` are city-frame metres rounded to float32 (then stored as float64); ``prob`` is stored as
  given (not rounded, not normalized);
- row order: sequences in mapping order; within a sequence, trajectory-major (K trajectories of 30
  rows each, in the given order), time-minor. K may differ between sequences.

Seq ids must be integers (Argoverse 1 file stems); they are stored exactly in float64 up to 2**53.
The file is written to a temporary name in the same directory and renamed into place, so a crash
never leaves a partial submission behind.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import h5py
import numpy as np
import numpy.typing as npt

from ftgn.atomic import write_file_atomic
from ftgn.errors import DataError
from ftgn.pipeline.config import AV1_FUTURE_STEPS

F64 = npt.NDArray[np.float64]

DATASET_NAME = "argoverse_forecasting"
FUTURE_FRAMES = AV1_FUTURE_STEPS
"""Rows per trajectory: the competition is Argoverse 1's (3 s at 10 Hz)."""
_MAX_EXACT_ID = 2**53


class SequenceIdError(DataError, ValueError):
    """A scene id the Argoverse 1 h5 cannot store: an :class:`~ftgn.errors.FtgnError` (one line
    and exit 1 in the CLI) that is still the ``ValueError`` callers of this module catch."""


def _seq_id(key: int | str) -> int:
    """Integer seq id of a key (an int or its decimal string, e.g. a CSV stem)."""
    try:
        sid = int(key)
    except (TypeError, ValueError):
        raise SequenceIdError(
            f"sequence id {key!r} is not an integer: the Argoverse 1 forecasting h5 stores "
            "integer sequence ids (an Argoverse 2 scenario id is a UUID: write the Argoverse 2 "
            "challenge parquet instead, ftgn predict --format av2 --out FILE.parquet)"
        ) from None
    if isinstance(key, float) or not (0 <= sid < _MAX_EXACT_ID):
        raise ValueError(f"sequence id {key!r} is not an integer in [0, 2**53)")
    return sid


def _rows(
    trajectories: Mapping[Any, Any],
    probabilities: Mapping[Any, Any] | None,
    future_frames: int,
) -> F64:
    """Build the (N, 3|4) float64 table; validates shapes and ids."""
    if not trajectories:
        raise ValueError("no trajectories to export")
    blocks: list[F64] = []
    seen: set[int] = set()
    ncol = 3 if probabilities is None else 4
    for key, value in trajectories.items():
        sid = _seq_id(key)
        if sid in seen:
            raise ValueError(f"sequence id {sid} given twice")
        seen.add(sid)
        traj = np.asarray(value.detach().cpu() if hasattr(value, "detach") else value)
        if traj.ndim != 3 or traj.shape[1:] != (future_frames, 2) or traj.shape[0] < 1:
            raise ValueError(
                f"sequence {key!r}: trajectories must be (K >= 1, {future_frames}, 2), "
                f"got {traj.shape}"
            )
        k = traj.shape[0]
        block = np.empty((k * future_frames, ncol), np.float64)
        block[:, 0] = sid
        block[:, 1:3] = traj.reshape(-1, 2).astype(np.float32)
        if probabilities is not None:
            if key not in probabilities:
                raise ValueError(f"missing probabilities for sequence {key!r}")
            p = np.asarray(probabilities[key], dtype=np.float64)
            if p.shape != (k,):
                raise ValueError(f"sequence {key!r}: probabilities must be ({k},), got {p.shape}")
            block[:, 3] = np.repeat(p, future_frames)
        blocks.append(block)
    return np.concatenate(blocks, axis=0)


def write_forecasting_h5(
    output_dir: str | os.PathLike[str],
    trajectories: Mapping[int | str, Any],
    probabilities: Mapping[int | str, Any] | None = None,
    filename: str = "argoverse_forecasting_baseline",
    *,
    future_frames: int = FUTURE_FRAMES,
) -> Path:
    """Write ``<output_dir>/<filename>.h5`` (argoverse-api's argument convention); return its path.

    ``trajectories[seq_id]`` is (K, 30, 2) in the **city** frame; ``probabilities[seq_id]`` (K,).
    """
    data = _rows(trajectories, probabilities, future_frames)
    out_dir = Path(output_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    final = out_dir / f"{filename}.h5"

    def write(tmp: Path) -> None:
        with h5py.File(tmp, "w") as hf:
            hf.create_dataset(DATASET_NAME, data=data, compression="gzip", compression_opts=9)

    return write_file_atomic(final, write)


def read_forecasting_h5(
    path: str | os.PathLike[str], *, future_frames: int = FUTURE_FRAMES
) -> tuple[dict[int, F64], dict[int, F64] | None]:
    """Read a submission back: ({seq_id: (K, 30, 2)}, {seq_id: (K,)} or None), in file order.

    Rows of one sequence must be contiguous and come in whole trajectories whose probability is
    constant, as :func:`write_forecasting_h5` (and argoverse-api) write them.
    """
    with h5py.File(path, "r") as hf:
        data = np.asarray(hf[DATASET_NAME][()], dtype=np.float64)
    if data.ndim != 2 or data.shape[1] not in (3, 4):
        raise ValueError(f"{path}: dataset must be (N, 3 or 4), got {data.shape}")
    ids = data[:, 0]
    starts = np.flatnonzero(np.r_[True, ids[1:] != ids[:-1]])
    ends = np.r_[starts[1:], len(ids)]
    trajs: dict[int, F64] = {}
    probs: dict[int, F64] | None = {} if data.shape[1] == 4 else None
    for lo, hi in zip(starts.tolist(), ends.tolist(), strict=True):
        sid = int(ids[lo])
        if sid != ids[lo] or sid in trajs:
            raise ValueError(f"{path}: bad or non-contiguous sequence id {ids[lo]!r}")
        if (hi - lo) % future_frames:
            raise ValueError(f"{path}: sequence {sid} has {hi - lo} rows, not K * {future_frames}")
        block = data[lo:hi]
        trajs[sid] = block[:, 1:3].reshape(-1, future_frames, 2).copy()
        if probs is not None:
            p = block[:, 3].reshape(-1, future_frames)
            if np.any(p != p[:, :1]):
                raise ValueError(f"{path}: sequence {sid}: probability varies within a trajectory")
            probs[sid] = p[:, 0].copy()
    return trajs, probs
