"""The Argoverse 1 input format: ``RAW/<split dir>/data/*.csv`` with one vector map per city.

The city maps (``pruned_argoverse_<CITY>_<ID>_vector_map.xml``, the release's ``map_files``
folder, ``--maps``) are shared by every scene of a city and parsed once per process, when a scene
of the city first asks for its lanes.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import partial
from pathlib import Path

from ftgn.errors import ConfigError
from ftgn.pipeline.av1.sequence import read_sequence
from ftgn.pipeline.av1.vector_map import VectorMaps, find_map_files
from ftgn.pipeline.config import (
    MAX_LANE_POINTS,
    SceneConfig,
)
from ftgn.pipeline.inputs import FormatStages, discover_splits
from ftgn.pipeline.maps import LaneIndex, MapStore
from ftgn.pipeline.records import RawSequence

AV1_SPLIT_DIRS = {"train": "train", "val": "val", "test": "test_obs", "test_obs": "test_obs"}
"""Split name → folder name of the Argoverse 1 release (``<split>/data/*.csv``)."""
MAPS_FOLDER = "map_files"
"""The release's folder of city vector maps, next to the split folders."""


def _scene_order(p: Path) -> tuple[int, str]:
    """Numbered sequences in numeric order: ``2.csv`` before ``10.csv``."""
    return (len(p.stem), p.stem)


def _csv_files(folder: Path) -> list[Path]:
    data = folder / "data" if (folder / "data").is_dir() else folder
    return sorted(data.glob("*.csv"), key=_scene_order) if data.is_dir() else []


def find_maps_folder(path: Path) -> Path:
    """The release's ``map_files`` folder next to one of ``path``'s parents."""
    for parent in Path(path).resolve().parents:
        if (parent / MAPS_FOLDER).is_dir():
            return parent / MAPS_FOLDER
    raise ConfigError(f"no {MAPS_FOLDER} folder above {path}; pass --maps")


@dataclass(frozen=True)
class Av1Format(FormatStages):
    name: str = "av1"

    def discover(self, raw: Path, splits: Sequence[str] | None) -> dict[str, list[Path]]:
        return discover_splits(
            raw, splits, AV1_SPLIT_DIRS, _csv_files, "CSV files", "RAW/<split>/data/*.csv"
        )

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

    def open_maps(
        self, map_files: Mapping[str, str | Path], max_points: int = MAX_LANE_POINTS
    ) -> MapStore:
        return MapStore(VectorMaps.of(map_files), max_points)

    def maps_for_input(
        self, path: Path, maps_dir: Path | None, max_points: int = MAX_LANE_POINTS
    ) -> MapStore:
        """``maps_dir``, else the ``map_files`` folder above ``path``: looked for (and a
        ConfigError when there is none) only once a scene asks for a city's lanes."""
        return MapStore(VectorMaps(partial(self._maps_near, Path(path), maps_dir)), max_points)

    def _maps_near(self, path: Path, maps_dir: Path | None) -> dict[str, Path]:
        return self.map_files(maps_dir if maps_dir is not None else find_maps_folder(path))

    def _parse(self, path: Path, split: str, config: SceneConfig) -> RawSequence:
        return read_sequence(path, split, config)

    def _lanes(
        self, raw: RawSequence, path: Path, config: SceneConfig, city_maps: MapStore
    ) -> LaneIndex:
        return city_maps[raw.city]
