"""Frozen, keyword-only configuration records.

Every threshold and count of the pipeline lives here, once. Configs are built in the CLI and
passed explicitly; their canonical JSON form is hashed into the dataset version id.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import typing
from dataclasses import dataclass, field
from typing import Any, Literal, Self, TypeVar

from ftgn.errors import ConfigError

T = TypeVar("T")

AV1_OBS_STEPS = 20
"""Argoverse 1: 2 s observed at 10 Hz ..."""
AV1_FUTURE_STEPS = 30
"""... and 3 s to forecast."""
FRAME_RATE_HZ = 10.0
"""Both Argoverse releases sample every track at 10 Hz."""
AV1_CITIES: tuple[str, ...] = ("MIA", "PIT")
AV1_CITY_MAP_IDS: dict[str, int] = {"MIA": 10316, "PIT": 10314}
AV2_CITIES: tuple[str, ...] = (
    "austin", "dearborn", "miami", "palo-alto", "pittsburgh", "washington-dc",
)  # fmt: skip
"""City names as Argoverse 2 spells them (its ``city`` column)."""
AV2_OBS_STEPS = 50
"""Argoverse 2: 5 s observed at 10 Hz ..."""
AV2_FUTURE_STEPS = 60
"""... and 6 s to forecast."""
MAX_LANE_POINTS = 10
"""Lane centerlines with more waypoints are resampled (arc length) to this many."""
INPUT_FORMATS: tuple[str, ...] = ("av1", "av2")
"""Raw input formats ``build-cache`` reads (``ftgn.pipeline.format_registry``)."""


@dataclass(frozen=True, kw_only=True)
class SceneConfig:
    """How one raw sequence becomes one normalized scene (FTGN_SPEC §1)."""

    obs_steps: int = AV1_OBS_STEPS
    """Observed steps; the AGENT's last observed frame (index obs_steps - 1) is the origin."""
    future_steps: int = AV1_FUTURE_STEPS
    """Ground-truth steps after the observation window (0 for a test split)."""
    frame_rate_hz: float = FRAME_RATE_HZ
    timestamp_jitter_s: float = 0.03
    """A timestamp may deviate this much from the 10 Hz grid before the file is rejected."""
    heading_points: int = 6
    """The heading is the mean 2-step displacement over this many last observed points."""
    lane_query_radius_m: float = 50.0
    """Half side of the axis-aligned square of Argoverse's lane query."""
    lane_query: Literal["all_agents", "agent"] = "all_agents"
    """Query lanes around every observed point of every agent (FTGN) or the AGENT only."""
    edge_distance_m: float = 2.0
    """Agent–lane edge when a lane waypoint is strictly closer than this."""
    max_lane_points: int = MAX_LANE_POINTS
    """Lane centerlines are resampled (arc length) to this many points when they have more."""
    cities: tuple[str, ...] = AV1_CITIES

    def __post_init__(self) -> None:
        if self.obs_steps < self.heading_points or self.heading_points < 3:
            raise ConfigError("need obs_steps >= heading_points >= 3", field="heading_points")
        if self.future_steps < 0:
            raise ConfigError("future_steps must be >= 0", field="future_steps")
        if self.lane_query not in ("all_agents", "agent"):
            raise ConfigError(
                f"lane_query must be 'all_agents' or 'agent', got {self.lane_query!r}",
                field="lane_query",
            )
        for name in ("frame_rate_hz", "lane_query_radius_m", "edge_distance_m"):
            if getattr(self, name) <= 0:
                raise ConfigError(f"{name} must be > 0", field=name)
        if self.max_lane_points < 2:
            raise ConfigError("max_lane_points must be >= 2", field="max_lane_points")

    @property
    def total_steps(self) -> int:
        """Observed plus future steps of a scene."""
        return self.obs_steps + self.future_steps

    @property
    def frame_period_s(self) -> float:
        """Seconds between two frames (1 / the sampling rate)."""
        return 1.0 / self.frame_rate_hz

    def for_split(self, split: str) -> Self:
        """The test split of Argoverse 1 has no future: the same config with future_steps = 0."""
        if split.startswith("test"):
            return dataclasses.replace(self, future_steps=0)
        return self


FORMAT_SCENE_FIELDS: dict[str, dict[str, Any]] = {
    "av1": {"obs_steps": AV1_OBS_STEPS, "future_steps": AV1_FUTURE_STEPS, "cities": AV1_CITIES},
    "av2": {"obs_steps": AV2_OBS_STEPS, "future_steps": AV2_FUTURE_STEPS, "cities": AV2_CITIES},
}
"""What each input format sets in its scene config, the one place it is written: its step counts
and cities (both sample at FRAME_RATE_HZ). Every other field is the format-free default."""


def format_scene_config(input_format: str, **changes: Any) -> SceneConfig:
    """A format's scene config (:data:`FORMAT_SCENE_FIELDS`), with ``changes`` applied: Argoverse 1
    is 20 + 30 steps in MIA and PIT, Argoverse 2 50 + 60 steps in its six cities."""
    if input_format not in FORMAT_SCENE_FIELDS:
        raise ConfigError(
            f"format {input_format!r}; expected one of {list(FORMAT_SCENE_FIELDS)}", field="format"
        )
    return SceneConfig(**{**FORMAT_SCENE_FIELDS[input_format], **changes})


def av2_scene_config(**changes: Any) -> SceneConfig:
    """The scene config for Argoverse 2: AV2's observed and future steps and its cities."""
    return format_scene_config("av2", **changes)


@dataclass(frozen=True, kw_only=True)
class AugmentConfig:
    """FTGN's training augmentation (FTGN_SPEC §3.3), cached as parameters per variant."""

    variants: int = 0
    scale_min: float = 0.75
    scale_max: float = 1.25
    offset_std_m: float = 0.2
    min_vectors_for_offset: int = 3
    """Polylines with fewer vectors are neither scaled nor shifted (as in the official code)."""

    def __post_init__(self) -> None:
        if self.variants < 0:
            raise ConfigError("augment variants must be >= 0", field="variants")
        if not 0 < self.scale_min <= self.scale_max:
            raise ConfigError("need 0 < scale_min <= scale_max", field="scale_min")
        if self.offset_std_m < 0:
            raise ConfigError("offset_std_m must be >= 0", field="offset_std_m")


_FORMAT_SCENE = SceneConfig()
"""The marker default of ``CacheConfig.scene``, replaced by :func:`format_scene_config` of the
config's format. It is told apart by identity: a scene config passed explicitly, even one equal
to it, is kept as it is."""


@dataclass(frozen=True, kw_only=True)
class CacheConfig:
    """How scenes are grouped and written into Zarr shards.

    ``scene`` defaults to the format's scene config (``CacheConfig(format="av2")`` reads AV2's
    50 + 60 steps and its cities); a ``scene`` passed explicitly is kept as it is.
    """

    scenes_per_shard: int = 512
    compression_level: int = 5
    """zstd level of the shard arrays."""
    scene: SceneConfig = _FORMAT_SCENE
    augment: AugmentConfig = field(default_factory=AugmentConfig)
    format: str = "av1"
    """Raw input format, one of INPUT_FORMATS (``ftgn.pipeline.format_registry``)."""

    def __post_init__(self) -> None:
        if self.format not in INPUT_FORMATS:
            raise ConfigError(
                f"format {self.format!r}; expected one of {list(INPUT_FORMATS)}", field="format"
            )
        if self.scene is _FORMAT_SCENE:
            object.__setattr__(self, "scene", format_scene_config(self.format))
        if self.scenes_per_shard < 1:
            raise ConfigError("scenes_per_shard must be >= 1", field="scenes_per_shard")
        if not 1 <= self.compression_level <= 22:
            raise ConfigError("compression_level must be in 1..22", field="compression_level")


def to_dict(config: Any) -> dict[str, Any]:
    """Plain JSON-able dict of a (nested) config dataclass."""
    plain: dict[str, Any] = json.loads(json.dumps(dataclasses.asdict(config)))
    return plain


def canonical_json(config: Any) -> str:
    """Sorted, whitespace-free JSON: the form that is hashed into version ids."""
    return json.dumps(to_dict(config), sort_keys=True, separators=(",", ":"))


def config_hash(config: Any) -> str:
    """sha256 of :func:`canonical_json` of ``config``."""
    return hashlib.sha256(canonical_json(config).encode()).hexdigest()


def from_dict(cls: type[T], data: dict[str, Any]) -> T:
    """Build a config dataclass from a dict, rejecting unknown keys by name."""
    if not dataclasses.is_dataclass(cls):
        raise TypeError(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise ConfigError(
            f"unknown {cls.__name__} keys {unknown}; expected some of {sorted(fields)}"
        )
    hints = typing.get_type_hints(cls)  # the fields' types, resolved (not their spelling)
    kwargs: dict[str, Any] = {}
    for name, value in data.items():
        nested = hints.get(name)
        if (isinstance(nested, type) and dataclasses.is_dataclass(nested)
                and isinstance(value, dict)):  # fmt: skip
            value = from_dict(nested, value)
        elif isinstance(value, list):
            value = tuple(value)
        kwargs[name] = value
    try:
        return cls(**kwargs)
    except TypeError as exc:
        raise ConfigError(f"bad {cls.__name__}: {exc}") from exc
