"""Grouping a sequence table's rows into ordered tracks (shared by the AV1 and AV2 readers)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ftgn.pipeline.records import I32, I64


@dataclass(frozen=True, eq=False)
class TrackRows:
    rows: I64
    """(R,) table row of each output row: tracks in the given order, frames ascending."""
    frame: np.ndarray
    """(R,) frame of each output row."""
    offsets: I32
    """(A + 1,) output-row offsets of each track."""
    duplicate_row: int | None
    """Table row of the first repeated (track, frame) pair, or None."""

    def frames_of(self, k: int) -> np.ndarray:
        return self.frame[self.offsets[k] : self.offsets[k + 1]]


def group_rows(code: I64, order: I64, frame: np.ndarray) -> TrackRows:
    """``code``: (R,) track code per table row; ``order``: track codes in output order."""
    ntracks = order.shape[0]
    rank = np.empty(ntracks, np.int64)
    rank[order] = np.arange(ntracks)
    row_rank = rank[code]
    rows = np.lexsort((frame, row_rank))
    sorted_rank, sorted_frame = row_rank[rows], frame[rows]
    dup = (np.diff(sorted_rank) == 0) & (np.diff(sorted_frame) == 0)
    duplicate = int(rows[int(np.argmax(dup)) + 1]) if dup.any() else None
    offsets = np.zeros(ntracks + 1, np.int32)
    np.cumsum(np.bincount(sorted_rank, minlength=ntracks), out=offsets[1:])
    return TrackRows(rows=rows, frame=sorted_frame, offsets=offsets, duplicate_row=duplicate)


def missing_frames(frames: np.ndarray, expected: int) -> np.ndarray:
    """Frames in 0..expected-1 that ``frames`` lacks."""
    have = np.zeros(expected, bool)
    have[frames[(frames >= 0) & (frames < expected)]] = True
    return np.flatnonzero(~have)


def first_appearance_codes(ids: np.ndarray) -> tuple[I64, dict[str, int], I64]:
    """Track code per row, numbered in order of first appearance (a dict beats sorting object
    arrays): ``(code (R,), id -> code, first row of each code (A,))``."""
    seen: dict[str, int] = {}
    code = np.fromiter((seen.setdefault(t, len(seen)) for t in ids.tolist()), np.int64, len(ids))
    # Codes count up in order of appearance, so code k first occurs where the running max hits k.
    first_row = np.searchsorted(np.maximum.accumulate(code), np.arange(len(seen)))
    return code, seen, first_row
