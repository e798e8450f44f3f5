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
    if not av1 and not av2:
        hint = misplaced_input_hint(raw)
        if hint:
            raise ConfigError(hint, path=raw)
    if av1 == av2:
        what = "both AV1 CSV and AV2 parquet inputs" if av1 else "no AV1 CSV or AV2 parquet inputs"
        raise ConfigError(f"cannot detect the input format: {what}; pass --format", path=raw)
    return "av2" if av2 else "av1"


def misplaced_input_hint(raw: Path) -> str | None:
    """What a folder given as the release root RAW is instead, when it is a recognizable other
    thing: an ftgn cache, one split's ``data/`` folder or one split's folder; else None."""
    if (
        (raw / "LATEST").is_file()
        or next(raw.glob("v-*/manifest.json"), None)
        or (raw / "manifest.json").is_file()
    ):
        return (
            "is an ftgn cache (it holds a manifest); build-cache reads raw Argoverse data: "
            "pass the release root RAW (RAW/train/data/*.csv, RAW/val/data/*.csv)"
        )
    if next(raw.glob("*.csv"), None) is not None:
        in_data = raw.name == "data"
        split, root = (raw.parent.name, raw.parent.parent) if in_data else (raw.name, raw.parent)
        return (f"holds CSVs itself: this is one split's {'data/ ' if in_data else ''}folder; "
                f"pass the release root RAW (RAW/{split}/data/*.csv), here {root}")  # fmt: skip
    if next(raw.glob("data/*.csv"), None) is not None:
        return (f"holds data/*.csv: this is one split's folder; pass the release root RAW "
                f"(RAW/{raw.name}/data/*.csv), here {raw.parent}")  # fmt: skip
    if next(raw.glob("scenario_*.parquet"), None) or next(raw.glob("*/scenario_*.parquet"), None):
        return ("holds Argoverse 2 scenarios itself: this is one split's folder or one scenario's; "
                "pass the release root RAW (RAW/train/<id>/scenario_<id>.parquet)")  # fmt: skip
    return None
