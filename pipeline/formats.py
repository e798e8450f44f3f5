"""Raw input formats: where a format's files live and how one input becomes one scene record.

Every format produces the same :class:`SceneRecord` through the same stages
(``read → normalize → select_lanes → temporal_edges``); a format only decides how inputs are
discovered, which files make up one input (hashed into the dataset version), its default
:class:`SceneConfig` and how one input is read.

- ``av1``: ``RAW/<split dir>/data/*.csv`` with one vector map per city (``--maps``), parsed once
  per process (:class:`MapStore`).
- ``av2``: ``RAW/<split>/<scenario_id>/scenario_<scenario_id>.parquet`` next to its own local map
  ``log_map_archive_<scenario_id>.json``: the lane index is built per scenario (maps are small).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

from ftgn.errors import ConfigError
from ftgn.pipeline.av1.csv import read_sequence
from ftgn.pipeline.av1.vector_map import find_map_files
from ftgn.pipeline.av2.map import map_file_for, read_lane_table
from ftgn.pipeline.av2.scenario import read_scenario
from ftgn.pipeline.config import INPUT_FORMATS, SceneConfig, av2_scene_config
from ftgn.pipeline.maps import LaneIndex, MapStore
from ftgn.pipeline.records import SceneRecord
from ftgn.pipeline.scene import build_scene

SPLITS: tuple[str, ...] = ("train", "val", "test")
AV1_SPLIT_DIRS = {"train": "train", "val": "val", "test": "test_obs", "test_obs": "test_obs"}
"""Split name → folder name of the Argoverse 1 release (``<split>/data/*.csv``)."""
AV2_SPLIT_DIRS = {"train": "train", "val": "val", "test": "test", "test_obs": "test"}
"""Split name → folder name of the Argoverse 2 release (``<split>/<scenario_id>/``)."""


class InputFormat(Protocol):
    name: str

    def discover(self, raw: Path, splits: Sequence[str] | None) -> dict[str, list[Path]]:
        """Split → sorted input paths (one per scene)."""
        ...

    def input_files(self, path: Path) -> list[Path]:
        """The files that make up one input (all hashed into the dataset version)."""
        ...

    def map_files(self, maps_dir: Path | None) -> dict[str, Path]:
        """City → shared map file (hashed once per build); empty for per-scene maps."""
        ...

    def default_scene_config(self) -> SceneConfig: ...

    def open_maps(self, map_files: dict[str, Path], max_points: int) -> MapStore:
        """The map store a worker hands to :meth:`read_scene` (maps parsed lazily, once)."""
        ...

    def read_scene(
        self, path: Path, split: str, config: SceneConfig, city_maps: MapStore
    ) -> SceneRecord:
        """Read one input and build its scene; InputError for a bad input."""
        ...


def _wanted(splits: Sequence[str] | None, known: dict[str, str]) -> list[str]:
    wanted = list(splits) if splits else list(SPLITS)
    for split in wanted:
        if split not in known:
            raise ConfigError(f"unknown split {split!r}; expected one of {', '.join(SPLITS)}")
    return wanted


def _scene_order(p: Path) -> tuple[int, str]:
    return (len(p.stem), p.stem)


@dataclass(frozen=True)
class Av1Format:
    name: str = "av1"

    def discover(self, raw: Path, splits: Sequence[str] | None) -> dict[str, list[Path]]:
        raw = Path(raw)
        if not raw.is_dir():
            raise ConfigError("raw data folder not found", path=raw)
        wanted = _wanted(splits, AV1_SPLIT_DIRS)
        out: dict[str, list[Path]] = {}
        for split in wanted:
            name = "test" if split.startswith("test") else split
            folder = raw / AV1_SPLIT_DIRS[split] / "data"
            if not folder.is_dir():
                folder = raw / AV1_SPLIT_DIRS[split]
            if folder.is_dir():
                files = sorted(folder.glob("*.csv"), key=_scene_order)
                if files:
                    out[name] = files
        if not out:
            raise ConfigError(
                f"no CSV files for splits {wanted} (expected RAW/<split>/data/*.csv)", path=raw
            )
        return out

    def input_files(self, path: Path) -> list[Path]:
        return [path]

    def map_files(self, maps_dir: Path | None) -> dict[str, Path]:
        if maps_dir is None:
            raise ConfigError("format av1 needs the folder of city vector maps (--maps)")
        found = find_map_files(maps_dir)
        if not found:
            raise ConfigError(
                "no vector maps (pruned_argoverse_<CITY>_<ID>_vector_map.xml)", path=maps_dir
            )
        return found

    def default_scene_config(self) -> SceneConfig:
        return SceneConfig()

    def open_maps(self, map_files: dict[str, Path], max_points: int) -> MapStore:
        return MapStore(map_files, max_points)

    def read_scene(
        self, path: Path, split: str, config: SceneConfig, city_maps: MapStore
    ) -> SceneRecord:
        raw = read_sequence(path, split, config)
        return build_scene(raw, city_maps[raw.city], split, config)


@dataclass(frozen=True)
class Av2Format:
    name: str = "av2"

    def discover(self, raw: Path, splits: Sequence[str] | None) -> dict[str, list[Path]]:
        raw = Path(raw)
        if not raw.is_dir():
            raise ConfigError("raw data folder not found", path=raw)
        wanted = _wanted(splits, AV2_SPLIT_DIRS)
        out: dict[str, list[Path]] = {}
        for split in wanted:
            name = "test" if split.startswith("test") else split
            folder = raw / AV2_SPLIT_DIRS[split]
            if folder.is_dir():
                files = sorted(folder.glob("*/scenario_*.parquet"), key=lambda p: p.parent.name)
                if files:
                    out[name] = files
        if not out:
            raise ConfigError(
                f"no scenario files for splits {wanted} (expected "
                "RAW/<split>/<scenario_id>/scenario_<scenario_id>.parquet)",
                path=raw,
            )
        return out

    def input_files(self, path: Path) -> list[Path]:
        maps = sorted(path.parent.glob("log_map_archive_*.json"))
        return [path, *maps]

    def map_files(self, maps_dir: Path | None) -> dict[str, Path]:
        return {}

    def default_scene_config(self) -> SceneConfig:
        return av2_scene_config()

    def open_maps(self, map_files: dict[str, Path], max_points: int) -> MapStore:
        return MapStore({}, max_points)  # every scenario carries its own small map

    def read_scene(
        self, path: Path, split: str, config: SceneConfig, city_maps: MapStore
    ) -> SceneRecord:
        raw = read_scenario(path, split, config)
        table = read_lane_table(map_file_for(path), raw.city, config.max_lane_points)
        return build_scene(raw, LaneIndex.build(table, config.max_lane_points), split, config)


FORMATS: dict[str, InputFormat] = {"av1": Av1Format(), "av2": Av2Format()}
assert tuple(FORMATS) == INPUT_FORMATS


def get_format(name: str) -> InputFormat:
    if name not in FORMATS:
        raise ConfigError(f"format {name!r}; expected one of {list(FORMATS)}", field="format")
    return FORMATS[name]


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
