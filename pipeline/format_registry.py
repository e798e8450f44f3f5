"""The registry of raw input formats: name → format object, and telling a raw folder's format.

The interface and what every format shares (the two stages, the rule that an input error names
its file) live in :mod:`ftgn.pipeline.inputs`; each format is one adapter next to its readers:

- ``av1`` (:mod:`ftgn.pipeline.av1.format`): ``RAW/<split dir>/data/*.csv`` with one vector map
  per city (``--maps``), parsed once per process.
- ``av2`` (:mod:`ftgn.pipeline.av2.format`): ``RAW/<split>/<scenario_id>/scenario_<id>.parquet``
  next to its own local map ``log_map_archive_<id>.json``.
"""

from __future__ import annotations

from pathlib import Path

from ftgn.errors import ConfigError
from ftgn.pipeline.av1.format import AV1_SPLIT_DIRS, Av1Format
from ftgn.pipeline.av2.format import AV2_SPLIT_DIRS, Av2Format
from ftgn.pipeline.config import INPUT_FORMATS
from ftgn.pipeline.inputs import SPLITS, InputFormat, naming_file

__all__ = [
    "AV1_SPLIT_DIRS",
    "AV2_SPLIT_DIRS",
    "FORMATS",
    "SPLITS",
    "Av1Format",
    "Av2Format",
    "InputFormat",
    "detect_format",
    "format_of_input",
    "get_format",
    "naming_file",
]

FORMATS: dict[str, InputFormat] = {"av1": Av1Format(), "av2": Av2Format()}
assert tuple(FORMATS) == INPUT_FORMATS


def get_format(name: str) -> InputFormat:
    if name not in FORMATS:
        raise ConfigError(f"format {name!r}; expected one of {list(FORMATS)}", field="format")
    return FORMATS[name]


def format_of_input(path: Path) -> InputFormat:
    """The format of one input file by its name: ``*.parquet`` is an AV2 scenario, anything else
    an AV1 CSV (whose reader then says what it expected)."""
    return FORMATS["av2" if Path(path).suffix == ".parquet" else "av1"]


def detect_format(raw: Path) -> str:
    """``av2`` when split folders hold scenario folders with parquet files, ``av1`` when they
    hold ``data/*.csv`` (or ``*.csv``); a ConfigError when neither or both are found."""
    raw = Path(raw)
    if not raw.is_dir():
        raise ConfigError("raw data folder not found", path=raw)
    av2 = any(
        next(raw.glob(f"{d}/*/scenario_*.parquet"), None) for d in set(AV2_SPLIT_DIRS.values())
    )
    av1 = any(
        next(raw.glob(f"{d}/data/*.csv"), None) or next(raw.glob(f"{d}/*.csv"), None)
        for d in set(AV1_SPLIT_DIRS.values())
    )
    if av1 == av2:
        what = "both AV1 CSV and AV2 parquet inputs" if av1 else "no AV1 CSV or AV2 parquet inputs"
        raise ConfigError(f"cannot detect the input format: {what}; pass --format", path=raw)
    return "av2" if av2 else "av1"
