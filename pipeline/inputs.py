"""One input → one scene: the interface every raw format implements, and what they all share.

Every format produces the same :class:`SceneRecord` through the same two stages, which
:meth:`InputFormat.read_scene` composes: :meth:`~InputFormat.read_raw` (read and validate one
input; no map is looked at) and :meth:`~InputFormat.build_scene` (``normalize → select_lanes →
temporal_edges``, :mod:`ftgn.pipeline.scene`, with the lanes of the input's map). A format decides
how inputs are discovered, which files make up one input (hashed into the dataset version), its
step counts, frame rate and cities (``pipeline/config.py``), how one input is read and where its
lanes come from (a :class:`~ftgn.pipeline.maps.LaneLoader` for a :class:`MapStore`).

One rule lives here for every caller (build-cache's workers, ``ftgn-prep inspect``): an
:class:`InputError` raised by a stage names the input's file (:func:`naming_file`).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Protocol

from ftgn.errors import ConfigError, InputError
from ftgn.pipeline import scene as stages
from ftgn.pipeline.config import MAX_LANE_POINTS, SceneConfig, format_scene_config
from ftgn.pipeline.maps import LaneIndex, MapStore
from ftgn.pipeline.records import RawSequence, SceneRecord

SPLITS: tuple[str, ...] = ("train", "val", "test")


class InputFormat(Protocol):
    @property
    def name(self) -> str: ...

    def discover(self, raw: Path, splits: Sequence[str] | None) -> dict[str, list[Path]]:
        """Split → sorted input paths (one per scene)."""
        ...

    def input_files(self, path: Path) -> list[Path]:
        """The files that make up one input (all hashed into the dataset version)."""
        ...

    def map_files(self, maps_dir: Path | None) -> dict[str, Path]:
        """City → shared map file (hashed once per build); empty for per-scene maps."""
        ...

    def default_scene_config(self) -> SceneConfig:
        """The format's step counts, frame rate and cities; every other field at its default."""
        ...

    def open_maps(
        self, map_files: Mapping[str, str | Path], max_points: int = MAX_LANE_POINTS
    ) -> MapStore:
        """The map store a worker hands to :meth:`read_scene` (maps parsed lazily, once)."""
        ...

    def maps_for_input(
        self, path: Path, maps_dir: Path | None, max_points: int = MAX_LANE_POINTS
    ) -> MapStore:
        """The maps of one input, looked for only when its scene first asks for lanes."""
        ...

    def read_raw(self, path: Path, split: str, config: SceneConfig) -> RawSequence:
        """Stage 1: read and validate one input; an InputError naming the file for a bad one."""
        ...

    def build_scene(
        self, raw: RawSequence, path: Path, split: str, config: SceneConfig, city_maps: MapStore
    ) -> SceneRecord:
        """Stage 2: the scene of a validated input; an InputError naming the file."""
        ...

    def read_scene(
        self, path: Path, split: str, config: SceneConfig, city_maps: MapStore
    ) -> SceneRecord:
        """Both stages: one input's scene; an InputError naming the file for a bad input."""
        ...


@contextmanager
def naming_file(path: str | Path) -> Iterator[None]:
    """Give every :class:`InputError` raised inside that names no file the input's ``path`` (a
    city without a map, say), so that a quarantine record and ``inspect`` say which input failed.
    An error that names a file (a broken map's own) keeps it."""
    try:
        yield
    except InputError as exc:
        if exc.path is not None:
            raise
        raise type(exc)(exc.reason, path=path, row=exc.row, field=exc.field) from None


class FormatStages:
    """What every format shares: its default scene config, the two stages and their error rule.

    A format has a ``name`` (a key of :data:`~ftgn.pipeline.config.FORMAT_SCENE_FIELDS`, which
    holds its step counts and cities) and supplies :meth:`_parse` (path → validated sequence) and
    :meth:`_lanes` (the lane index for a validated sequence).
    """

    name: str

    def default_scene_config(self) -> SceneConfig:
        return format_scene_config(self.name)

    def read_raw(self, path: Path, split: str, config: SceneConfig) -> RawSequence:
        with naming_file(path):
            return self._parse(Path(path), split, config)

    def build_scene(
        self, raw: RawSequence, path: Path, split: str, config: SceneConfig, city_maps: MapStore
    ) -> SceneRecord:
        with naming_file(path):
            index = self._lanes(raw, Path(path), config, city_maps)
            return stages.build_scene(raw, index, split, config)

    def read_scene(
        self, path: Path, split: str, config: SceneConfig, city_maps: MapStore
    ) -> SceneRecord:
        raw = self.read_raw(path, split, config)
        return self.build_scene(raw, path, split, config, city_maps)

    def _parse(self, path: Path, split: str, config: SceneConfig) -> RawSequence:
        raise NotImplementedError

    def _lanes(
        self, raw: RawSequence, path: Path, config: SceneConfig, city_maps: MapStore
    ) -> LaneIndex:
        raise NotImplementedError


def discover_splits(
    raw: Path,
    splits: Sequence[str] | None,
    split_dirs: Mapping[str, str],
    find: Callable[[Path], list[Path]],
    what: str,
    layout: str,
) -> dict[str, list[Path]]:
    """Split → sorted inputs that ``find`` lists in each split's release folder (``split_dirs``);
    ``test_obs`` is the ``test`` split. A ConfigError for an unknown split or for no ``what`` at
    all, saying the expected ``layout``."""
    raw = Path(raw)
    if not raw.is_dir():
        raise ConfigError("raw data folder not found", path=raw)
    wanted = list(splits) if splits else list(SPLITS)
    for split in wanted:
        if split not in split_dirs:
            raise ConfigError(f"unknown split {split!r}; expected one of {', '.join(SPLITS)}")
    out: dict[str, list[Path]] = {}
    for split in wanted:
        files = find(raw / split_dirs[split])
        if files:
            out["test" if split.startswith("test") else split] = files
    if not out:
        raise ConfigError(f"no {what} for splits {wanted} (expected {layout})", path=raw)
    return out
