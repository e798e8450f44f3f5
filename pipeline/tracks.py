"""The checks every sequence table ends with, shared by the AV1 and AV2 readers.

A reader validates what is its own (columns, cells, timestamps, which track is the AGENT) and
hands the rows here: they are grouped into ordered tracks (AGENT, AV, then OTHERS by first step,
ties by first row), a repeated (track, step) row, an AGENT without a row at some step and an AV
never observed are refused, and the :class:`RawSequence` is built. The format's own words
(:class:`TableWords`) go into the messages, so a user reads the column names of their file.

Row numbers, one rule for both formats: **data rows count from 1** in file order (:func:`data_row`);
a CSV's header is row 0, so a CSV's row N is its file line N + 1, which CSV messages add as
"(line N + 1)".
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa

from ftgn.errors import SequenceError
from ftgn.pipeline.records import F64, I8, I32, I64, RawSequence


def data_row(index: int) -> int:
    """The row number that messages report for table index ``index`` (0-based): 1-based."""
    return index + 1


def first_true_row(mask: np.ndarray) -> int:
    """The row number (:func:`data_row`) of the first True of a (R,) mask."""
    return data_row(int(np.argmax(mask)))


@dataclass(frozen=True, kw_only=True)
class TableWords:
    """How a format names things, for the messages of the shared checks."""

    agent: str
    """The AGENT track as the user knows it: ``AGENT`` or ``focal track '<id>'``."""
    agent_field: str
    av: str
    av_field: str
    track_field: str
    time_field: str
    step: str
    """What a frame index is called: ``step`` or ``timestep``."""
    first_line: int | None = None
    """File line of data row 1 (2 under a CSV header); None where rows have no lines."""
    row_lines: tuple[int, ...] | None = None
    """File line of each data row where lines were skipped (blank lines), else None."""

    def line(self, row: int) -> str:
        """`` (line N)`` for a row (:func:`data_row`) of a text table, else ``""``."""
        if self.row_lines is not None and 1 <= row <= len(self.row_lines):
            return f" (line {self.row_lines[row - 1]})"
        return "" if self.first_line is None else f" (line {row - 1 + self.first_line})"


def encode(
    values: np.ndarray,
    codes: Mapping[str, int],
    what: str,
    field: str,
    words: TableWords,
    path: Path,
) -> I8:
    """(R,) int8 code of each row's value; a SequenceError naming the first unknown value."""
    out = np.full(values.shape[0], -1, np.int8)
    for name, code in codes.items():
        out[values == name] = code
    _refuse_unknown(out, lambda i: values[i], codes, what, field, words, path)
    return out


def _refuse_unknown(
    out: I8,
    value_at: Callable[[int], object],
    codes: Mapping[str, int],
    what: str,
    field: str,
    words: TableWords,
    path: Path,
) -> None:
    """A SequenceError naming the first row coded -1 (``value_at``: its value by table index)."""
    if (out < 0).any():
        row = first_true_row(out < 0)
        raise SequenceError(
            f"unknown {what} {value_at(row - 1)!r}{words.line(row)}; "
            f"expected one of {list(codes)}",
            path=path, row=row, field=field,
        )  # fmt: skip


def dictionary_codes(values: pa.Array) -> tuple[I64, list[str]]:
    """(R,) code of each row, numbered in order of first appearance, and the value of each code.

    Arrow's hash encoding, in C++: on a few hundred rows it is several times faster than coding
    Python strings one by one. ``values`` must hold no nulls (the readers refuse them before).
    """
    import pyarrow.compute as pc  # here: ~40 ms to import, and AV1's fast path never needs it

    encoded = pc.dictionary_encode(values)
    if isinstance(encoded, pa.ChunkedArray):
        encoded = encoded.combine_chunks()
    return dictionary_array_codes(encoded)


def dictionary_array_codes(array: pa.DictionaryArray) -> tuple[I64, list[str]]:
    """:func:`dictionary_codes` of an already dictionary-coded, null-free column."""
    indices = array.indices
    if indices.null_count:
        raise ValueError("dictionary codes of a column with nulls")
    width = indices.type.bit_width // 8
    # Read the index buffer directly: pyarrow's to_numpy() costs ~1 ms a call here.
    raw = np.frombuffer(indices.buffers()[1], f"<i{width}", len(indices), indices.offset * width)
    return raw.astype(np.int64), array.dictionary.to_pylist()


def encode_codes(
    row_code: I64,
    names: list[str],
    codes: Mapping[str, int],
    what: str,
    field: str,
    words: TableWords,
    path: Path,
) -> I8:
    """:func:`encode` of a dictionary-coded column (``row_code``, ``names``): through its
    few distinct values, not row by row."""
    lut = np.array([codes.get(n, -1) for n in names] or [-1], np.int8)
    out: I8 = lut[row_code]
    _refuse_unknown(out, lambda i: names[row_code[i]], codes, what, field, words, path)
    return out


@dataclass(frozen=True, eq=False)
class TrackCodes:
    """Track code of every row, numbered in order of first appearance."""

    code: I64
    """(R,) track code of each row."""
    ids: tuple[str, ...]
    """(A,) track id of each code."""
    index: dict[str, int]
    """Track id → code."""
    first_row: I64
    """(A,) table index of each track's first row."""

    @classmethod
    def of(cls, ids: np.ndarray) -> TrackCodes:
        # A dict beats sorting object arrays on tables of a few hundred rows.
        seen: dict[str, int] = {}
        codes = (seen.setdefault(t, len(seen)) for t in ids.tolist())
        code = np.fromiter(codes, np.int64, len(ids))
        # Codes count up in order of appearance: code k first occurs where the running max hits k.
        first_row = np.searchsorted(np.maximum.accumulate(code), np.arange(len(seen)))
        return cls(code=code, ids=tuple(str(t) for t in seen), index=seen, first_row=first_row)

    @classmethod
    def of_codes(cls, code: I64, ids: list[str]) -> TrackCodes:
        """From a dictionary coding in order of first appearance (:func:`dictionary_codes`)."""
        first_row = np.searchsorted(np.maximum.accumulate(code), np.arange(len(ids)))
        index = {t: k for k, t in enumerate(ids)}
        return cls(code=code, ids=tuple(ids), index=index, first_row=first_row)

    def __len__(self) -> int:
        return len(self.ids)

    def per_track(
        self, values: np.ndarray, field: str, words: TableWords, path: Path
    ) -> np.ndarray:
        """(A,) the one value each track has in a per-row column; a SequenceError naming the first
        row that changes its track's value."""
        per_track = values[self.first_row]
        mixed = values != per_track[self.code]
        if mixed.any():
            row = first_true_row(mixed)
            track = self.ids[self.code[row - 1]]
            raise SequenceError(
                f"track {track!r} changes {field}{words.line(row)}; expected one value per track",
                path=path, row=row, field=field,
            )  # fmt: skip
        return per_track


@dataclass(frozen=True, kw_only=True, eq=False)
class SequenceRows:
    """One sequence table after its format's own checks: what :func:`raw_sequence` needs."""

    sequence_id: str
    city: str
    start_timestamp_s: float
    frame_time_s: F64
    """(T,) relative time of each frame (s); T = the steps the split expects."""
    tracks: TrackCodes
    track_kind: I8
    """(A,) AgentKind per track code: exactly one AGENT and one AV."""
    frame: I64
    """(R,) frame of each row, 0 ≤ frame < T."""
    time_value: np.ndarray
    """(R,) each row's time as the file writes it (for messages)."""
    city_xy: F64
    """(R, 2) city-frame position (m) of each row."""
    track_object_type: I8 | None = None
    """(A,) ObjectType code per track code, where the format has one."""
    track_category: I8 | None = None


@dataclass(frozen=True, eq=False)
class TrackRows:
    rows: I64
    """(R,) table index of each output row: tracks in the given order, frames ascending."""
    frame: np.ndarray
    """(R,) frame of each output row."""
    offsets: I32
    """(A + 1,) output-row offsets of each track."""
    duplicate: int | None
    """Table index of the first repeated (track, frame) pair, or None."""

    def frames_of(self, k: int) -> np.ndarray:
        return self.frame[self.offsets[k] : self.offsets[k + 1]]


def group_rows(
    code: I64, order: I64, frame: np.ndarray, time_ordered: bool | None = None
) -> TrackRows:
    """``code``: (R,) track code per table row; ``order``: track codes in output order."""
    ntracks = order.shape[0]
    rank = np.empty(ntracks, np.int64)
    rank[order] = np.arange(ntracks)
    row_rank = rank[code]
    if time_ordered is None:
        time_ordered = in_time_order(frame)
    # Rows in time order (AV1's rule): a stable sort by rank alone is the same permutation.
    rows = np.argsort(row_rank, kind="stable") if time_ordered else np.lexsort((frame, row_rank))
    sorted_rank, sorted_frame = row_rank[rows], frame[rows]
    dup = (np.diff(sorted_rank) == 0) & (np.diff(sorted_frame) == 0)
    duplicate = int(rows[int(np.argmax(dup)) + 1]) if dup.any() else None
    offsets = np.zeros(ntracks + 1, np.int32)
    np.cumsum(np.bincount(sorted_rank, minlength=ntracks), out=offsets[1:])
    return TrackRows(rows=rows, frame=sorted_frame, offsets=offsets, duplicate=duplicate)


def missing_frames(frames: np.ndarray, expected: int) -> np.ndarray:
    """Frames in 0..expected-1 that ``frames`` lacks."""
    have = np.zeros(expected, bool)
    have[frames[(frames >= 0) & (frames < expected)]] = True
    return np.flatnonzero(~have)


def in_time_order(frame: np.ndarray) -> bool:
    """Whether table rows come in non-decreasing frame order (AV1's rule), which lets the
    grouping below take exact shortcuts."""
    return frame.shape[0] < 2 or bool((frame[1:] >= frame[:-1]).all())


def track_order(t: SequenceRows, time_ordered: bool | None = None) -> I64:
    """Track codes in output order: AGENT, AV, then OTHERS by first step, ties by first row."""
    if time_ordered is None:
        time_ordered = in_time_order(t.frame)
    if time_ordered:
        first_step = t.frame[t.tracks.first_row].astype(np.int64)  # rows in time order
    else:
        first_step = np.full(len(t.tracks), np.iinfo(np.int64).max, np.int64)
        np.minimum.at(first_step, t.tracks.code, t.frame)
    return np.lexsort((t.tracks.first_row, first_step, t.track_kind))


def raw_sequence(t: SequenceRows, obs_steps: int, words: TableWords, path: Path) -> RawSequence:
    """Group the rows into ordered tracks and refuse what no format may hold."""
    steps = t.frame_time_s.shape[0]
    time_ordered = in_time_order(t.frame)
    order = track_order(t, time_ordered)
    grouped = group_rows(t.tracks.code, order, t.frame, time_ordered)
    if grouped.duplicate is not None:
        i = grouped.duplicate
        row = data_row(i)
        raise SequenceError(
            f"duplicate row for track {t.tracks.ids[t.tracks.code[i]]!r} at {words.time_field} "
            f"{t.time_value[i].item()!r}{words.line(row)}; expected one row per "
            f"({words.track_field}, {words.time_field})",
            path=path, row=row, field=words.track_field,
        )  # fmt: skip
    if grouped.frames_of(0).shape[0] != steps:
        missing = missing_frames(grouped.frames_of(0), steps)
        raise SequenceError(
            f"{words.agent} has no row at {words.step}(s) {missing[:5].tolist()}; expected a row "
            f"at each of the {steps} steps",
            path=path, field=words.agent_field,
        )  # fmt: skip
    if not (grouped.frames_of(1) < obs_steps).any():
        raise SequenceError(
            f"{words.av} has no row in the {obs_steps} observed steps; expected at least one",
            path=path, field=words.av_field,
        )  # fmt: skip
    rows = grouped.rows
    return RawSequence(
        sequence_id=t.sequence_id,
        city=t.city,
        start_timestamp_s=t.start_timestamp_s,
        frame_time_s=t.frame_time_s,
        track_ids=tuple(t.tracks.ids[k] for k in order.tolist()),
        track_kind=t.track_kind[order].astype(np.int8),
        track_offsets=grouped.offsets,
        frame=grouped.frame.astype(np.int16),
        city_xy=t.city_xy[rows],
        track_object_type=None if t.track_object_type is None else t.track_object_type[order],
        track_category=None if t.track_category is None else t.track_category[order],
    )
