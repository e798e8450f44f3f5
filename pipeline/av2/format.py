"""The Argoverse 2 input format: ``RAW/<split>/<scenario_id>/scenario_<scenario_id>.parquet``.

Each scenario carries its own small local map ``log_map_archive_<scenario_id>.json`` next to it:
the lane index is built per scenario, and there are no shared city maps.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

from ftgn.pipeline.av2.map import map_file_for, read_lane_table
from ftgn.pipeline.config import (
    MAX_LANE_POINTS,
    SceneConfig,
)
from ftgn.pipeline.inputs import FormatStages, discover_splits
from ftgn.pipeline.maps import LaneIndex, MapStore, NoCityMaps
from ftgn.pipeline.records import RawSequence

AV2_SPLIT_DIRS = {"train": "train", "val": "val", "test": "test", "test_obs": "test"}
"""Split name → folder name of the Argoverse 2 release (``<split>/<scenario_id>/``)."""


def _scenario_files(folder: Path) -> list[Path]:
    return sorted(folder.glob("*/scenario_*.parquet"), key=lambda p: p.parent.name)


@dataclass(frozen=True)
class Av2Format(FormatStages):
    name: str = "av2"

    def discover(self, raw: Path, splits: Sequence[str] | None) -> dict[str, list[Path]]:
        return discover_splits(
            raw, splits, AV2_SPLIT_DIRS, _scenario_files, "scenario files",
            "RAW/<split>/<scenario_id>/scenario_<scenario_id>.parquet",
        )  # fmt: skip

    def input_files(self, path: Path) -> list[Path]:
        maps = sorted(path.parent.glob("log_map_archive_*.json"))
        return [path, *maps]

    def map_files(self, maps_dir: Path | None) -> dict[str, Path]:
        return {}

    def open_maps(
        self, map_files: Mapping[str, str | Path], max_points: int = MAX_LANE_POINTS
    ) -> MapStore:
        return MapStore(NoCityMaps(), max_points)  # every scenario carries its own small map

    def maps_for_input(
        self, path: Path, maps_dir: Path | None, max_points: int = MAX_LANE_POINTS
    ) -> MapStore:
        return self.open_maps({}, max_points)

    def _parse(self, path: Path, split: str, config: SceneConfig) -> RawSequence:
        # Imported here: pyarrow's compute and parquet modules (~50 ms) are needed by AV2 only,
        # and every ftgn-prep run imports the format registry.
        from ftgn.pipeline.av2.scenario import read_scenario

        return read_scenario(path, split, config)

    def _lanes(
        self, raw: RawSequence, path: Path, config: SceneConfig, city_maps: MapStore
    ) -> LaneIndex:
        table = read_lane_table(map_file_for(path), raw.city, config.max_lane_points)
        return LaneIndex.build(table, config.max_lane_points)
