"""An Argoverse 1 CSV table → a validated :class:`RawSequence`: frames from timestamps, the
AGENT and the other tracks checked as every reader's tables are (``pipeline/tracks.py``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ftgn.errors import CsvFormatError, SequenceError
from ftgn.pipeline.av1.csv import MAX_CSV_BYTES, OBJECT_TYPES, CsvTable, read_csv_bytes
from ftgn.pipeline.config import SceneConfig
from ftgn.pipeline.records import AgentKind, RawSequence
from ftgn.pipeline.tracks import (
    SequenceRows,
    TrackCodes,
    encode_codes,
    first_true_row,
    raw_sequence,
)


def frame_indices(
    timestamps_s: np.ndarray, expected_steps: int, config: SceneConfig, path: str | Path
) -> tuple[np.ndarray, np.ndarray]:
    """Map raw timestamps to frame indices on the ``config.frame_rate_hz`` grid, tolerating jitter.

    Returns ``(frame per row, relative time of each frame)``.
    """
    if timestamps_s.shape[0] > 1 and bool((timestamps_s[1:] >= timestamps_s[:-1]).all()):
        # Sorted rows (the file's rule, checked before): a run-length code, no sort.
        new = np.empty(timestamps_s.shape[0], bool)
        new[0] = True
        np.not_equal(timestamps_s[1:], timestamps_s[:-1], out=new[1:])
        uniq = timestamps_s[new]
        inverse = np.cumsum(new) - 1
    else:
        uniq, inverse = np.unique(timestamps_s, return_inverse=True)
    if uniq.shape[0] != expected_steps:
        raise SequenceError(
            f"{uniq.shape[0]} distinct timestamps; expected {expected_steps} for this split",
            path=path,
            field="TIMESTAMP",
        )
    rel = uniq - uniq[0]
    grid = np.rint(rel * config.frame_rate_hz)
    off = np.abs(rel - grid * config.frame_period_s)
    worst = int(np.argmax(off))
    if off[worst] > config.timestamp_jitter_s or not np.array_equal(grid, np.arange(grid.shape[0])):
        step = np.diff(rel)
        k = int(np.argmax(np.abs(step - config.frame_period_s))) if step.size else 0
        raise SequenceError(
            f"timestamps are not {config.frame_rate_hz:g} Hz: step {k} → {k + 1} is "
            f"{step[k] if step.size else 0:.4f} s; expected {config.frame_period_s:g} s "
            f"± {config.timestamp_jitter_s:g} s",
            path=path,
            field="TIMESTAMP",
        )
    return inverse.astype(np.int16), rel


def parse_sequence(
    table: CsvTable, path: str | Path, split: str, config: SceneConfig
) -> RawSequence:
    """Validate the semantics of one sequence table and group its rows into ordered tracks."""
    p = path if isinstance(path, Path) else Path(path)
    words = table.words
    cfg = config.for_split(split)
    x, y, ts = table.x, table.y, table.timestamp
    if not (np.isfinite(x).all() and np.isfinite(y).all() and np.isfinite(ts).all()):
        for name, col in (("TIMESTAMP", ts), ("X", x), ("Y", y)):
            bad = ~np.isfinite(col)
            if bad.any():
                row = first_true_row(bad)
                raise CsvFormatError(
                    f"value {float(col[row - 1])!r} is not finite{words.line(row)}; "
                    "expected a finite float",
                    path=p, row=row, field=name,
                )  # fmt: skip
    back = np.diff(ts) < 0
    if back.any():
        row = first_true_row(back) + 1  # the later of the two rows
        raise SequenceError(
            f"rows are not sorted by TIMESTAMP ({float(ts[row - 1])!r} after "
            f"{float(ts[row - 2])!r}){words.line(row)}; expected time-sorted rows",
            path=p, row=row, field="TIMESTAMP",
        )  # fmt: skip

    cities = sorted(table.strings["CITY_NAME"][1])
    if len(cities) != 1 or cities[0] not in cfg.cities:
        raise SequenceError(
            f"city {cities}; expected one of {list(cfg.cities)}",
            path=p, field="CITY_NAME",
        )  # fmt: skip

    kind = encode_codes(
        *table.strings["OBJECT_TYPE"], OBJECT_TYPES, "object type", "OBJECT_TYPE", words, p
    )
    frame, rel_time = frame_indices(ts, cfg.total_steps, cfg, p)
    tracks = TrackCodes.of_codes(*table.strings["TRACK_ID"])
    track_kind = tracks.per_track(kind, "OBJECT_TYPE", words, p)
    for kcode in (AgentKind.AGENT, AgentKind.AV):
        n = int((track_kind == kcode).sum())
        if n != 1:
            raise SequenceError(
                f"{n} {kcode.name} tracks; expected exactly one", path=p, field="OBJECT_TYPE"
            )
    rows = SequenceRows(
        sequence_id=p.stem,
        city=str(cities[0]),
        start_timestamp_s=float(ts.min()),
        frame_time_s=rel_time,
        tracks=tracks,
        track_kind=track_kind,
        frame=frame,
        time_value=ts,
        city_xy=np.stack([x, y], axis=1),
    )
    return raw_sequence(rows, cfg.obs_steps, words, p)


def read_sequence(path: str | Path, split: str, config: SceneConfig) -> RawSequence:
    """Read and validate one AV1 CSV. ``split`` decides the expected step count."""
    p = Path(path)
    try:
        size = p.stat().st_size
        if size > MAX_CSV_BYTES:  # refuse before reading: a huge file must not exhaust memory
            raise CsvFormatError(
                f"file is {size / 1e6:.1f} MB; expected an Argoverse sequence of at most "
                f"{MAX_CSV_BYTES / 1e6:.0f} MB",
                path=p,
            )
        data = p.read_bytes()
    except OSError as exc:
        raise CsvFormatError(f"cannot read file ({exc.strerror})", path=p) from None
    return parse_sequence(read_csv_bytes(data, p), p, split, config)
