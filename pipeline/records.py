"""Typed records that flow between pipeline stages, and the enum code tables stored on disk.

Frames: ``city`` is the map's metric frame (metres); ``scene`` (a.k.a. normalized) is the frame
centred at the AGENT's last observed point and rotated so the AGENT heads along +y:
``scene_xy = R(rotation_rad) @ (city_xy - origin_city_xy)``.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from enum import IntEnum

import numpy as np
import numpy.typing as npt

F32 = npt.NDArray[np.float32]
F64 = npt.NDArray[np.float64]
I64 = npt.NDArray[np.int64]
I32 = npt.NDArray[np.int32]
I16 = npt.NDArray[np.int16]
I8 = npt.NDArray[np.int8]
U8 = npt.NDArray[np.uint8]


class AgentKind(IntEnum):
    """OBJECT_TYPE of Argoverse 1 (codes stored as int8)."""

    AGENT = 0
    AV = 1
    OTHERS = 2


class ObjectType(IntEnum):
    """Argoverse 2 ``object_type`` (stored as int8; schema enum ``object_type`` keys are the
    released lowercase strings). Argoverse 1 does not label types: its tracks are UNKNOWN."""

    VEHICLE = 0
    PEDESTRIAN = 1
    MOTORCYCLIST = 2
    CYCLIST = 3
    BUS = 4
    STATIC = 5
    BACKGROUND = 6
    CONSTRUCTION = 7
    RIDERLESS_BICYCLE = 8
    UNKNOWN = 9


class TrackCategory(IntEnum):
    """Argoverse 2 ``object_category`` (stored as int8, the released integer codes).

    Argoverse 1 default: the AGENT is the FOCAL_TRACK (the scored track), the AV and OTHERS are
    UNSCORED_TRACK (context only), as AV2 labels its own AV.
    """

    TRACK_FRAGMENT = 0
    UNSCORED_TRACK = 1
    SCORED_TRACK = 2
    FOCAL_TRACK = 3


def default_track_labels(kind: npt.ArrayLike) -> tuple[I8, I8]:
    """(object type, category) per track for a format without them (Argoverse 1), from the
    AgentKind codes: every type UNKNOWN; AGENT → FOCAL_TRACK, AV and OTHERS → UNSCORED_TRACK."""
    k = np.asarray(kind)
    types = np.full(k.shape, ObjectType.UNKNOWN, np.int8)
    cats = np.where(k == AgentKind.AGENT, TrackCategory.FOCAL_TRACK, TrackCategory.UNSCORED_TRACK)
    return types, cats.astype(np.int8)


class TurnDirection(IntEnum):
    """Lane turn_direction, coded as FTGN's lane feature: +1 RIGHT, -1 LEFT, 0 NONE."""

    LEFT = -1
    NONE = 0
    RIGHT = 1


class LaneType(IntEnum):
    """AV2 ``lane_type``; Argoverse 1 lanes are all VEHICLE."""

    VEHICLE = 0
    BIKE = 1
    BUS = 2


class LaneMark(IntEnum):
    """AV2 lane boundary mark types (``left_lane_mark_type`` / ``right_lane_mark_type``);
    Argoverse 1 maps have none: UNKNOWN."""

    DASH_SOLID_YELLOW = 0
    DASH_SOLID_WHITE = 1
    DASHED_WHITE = 2
    DASHED_YELLOW = 3
    DOUBLE_SOLID_YELLOW = 4
    DOUBLE_SOLID_WHITE = 5
    DOUBLE_DASH_YELLOW = 6
    DOUBLE_DASH_WHITE = 7
    SOLID_YELLOW = 8
    SOLID_WHITE = 9
    SOLID_DASH_WHITE = 10
    SOLID_DASH_YELLOW = 11
    SOLID_BLUE = 12
    NONE = 13
    UNKNOWN = 14


@dataclass(frozen=True, eq=False)
class RawSequence:
    """One validated Argoverse forecasting sequence (AV1 CSV or AV2 scenario), city coordinates.

    Tracks are ordered AGENT, AV, then OTHERS by first appearance; rows are time-sorted.
    """

    sequence_id: str
    """File stem (the Argoverse sequence id)."""
    city: str
    start_timestamp_s: float
    """Absolute TIMESTAMP of the first row (s)."""
    frame_time_s: F64
    """(T,) float64 relative time of each frame (s), frame 0 at 0.0; T = obs + future steps."""
    track_ids: tuple[str, ...]
    """(A,) TRACK_ID per track, in track order."""
    track_kind: I8
    """(A,) AgentKind code per track."""
    track_offsets: I32
    """(A + 1,) row offsets of each track into the flat row arrays."""
    frame: I16
    """(R,) frame index (0 ≤ frame < T) of each row, grouped by track, ascending within a track."""
    city_xy: F64
    """(R, 2) float64 city-frame position (m) of each row."""
    track_object_type: I8 | None = None
    """(A,) ObjectType code per track; None: the format has none (AV1 defaults apply)."""
    track_category: I8 | None = None
    """(A,) TrackCategory code per track; None: the format has none (AV1 defaults apply)."""

    def track_labels(self) -> tuple[I8, I8]:
        """(A,) object type and (A,) category codes, AV1 defaults where the format has none."""
        types, cats = default_track_labels(self.track_kind)
        if self.track_object_type is not None:
            types = self.track_object_type
        if self.track_category is not None:
            cats = self.track_category
        return types, cats


@dataclass(frozen=True, eq=False)
class LaneTable:
    """The lanes of one city map (read-only; parsed once per process)."""

    city: str
    lane_id: I64
    """(L,) lane ids, ascending."""
    centerline_offsets: I32
    """(L + 1,) point offsets into ``centerline_xy``."""
    centerline_xy: F64
    """(P, 2) float64 city-frame centerline points (m)."""
    turn_direction: I8
    """(L,) TurnDirection code."""
    is_intersection: npt.NDArray[np.bool_]
    has_traffic_control: npt.NDArray[np.bool_]
    l_neighbor: I64
    """(L,) left neighbour lane id, -1 if none."""
    r_neighbor: I64
    """(L,) right neighbour lane id, -1 if none."""
    predecessor_offsets: I32
    predecessors: I64
    successor_offsets: I32
    successors: I64
    lane_type: I8 | None = None
    """(L,) LaneType code; None: the format has none (all VEHICLE)."""
    left_mark: I8 | None = None
    """(L,) LaneMark code of the left boundary; None: the format has none (all UNKNOWN)."""
    right_mark: I8 | None = None
    """(L,) LaneMark code of the right boundary; None: as ``left_mark``."""

    def __len__(self) -> int:
        return int(self.lane_id.shape[0])

    def lane_labels(self) -> tuple[I8, I8, I8]:
        """(L,) lane type, left and right mark codes, Argoverse 1 defaults where absent."""
        n = len(self)
        return (
            np.full(n, LaneType.VEHICLE, np.int8) if self.lane_type is None else self.lane_type,
            np.full(n, LaneMark.UNKNOWN, np.int8) if self.left_mark is None else self.left_mark,
            np.full(n, LaneMark.UNKNOWN, np.int8) if self.right_mark is None else self.right_mark,
        )


@dataclass(frozen=True, eq=False)
class SceneRecord:
    """One normalized scene: the unit the cache stores and the model consumes.

    Nodes are the agent polylines (indices 0..A-1: AGENT = 0, AV = 1, then OTHERS by first
    appearance) followed by the lane polylines (A..A+L-1, lanes in ascending lane id). Only agents
    with ≥ 2 observed points are kept. All ``*_xy`` arrays are in the scene frame (m) unless named
    ``city``.
    """

    scene_id: str
    """Argoverse sequence id (file stem)."""
    split: str
    city: str
    origin_city_xy: F64
    """(2,) float64 city position (m) of the AGENT at the last observed frame."""
    rotation_rad: float
    """alpha: scene_xy = R(alpha) (city_xy - origin); the AGENT's heading maps to +y."""
    start_timestamp_s: float
    """Absolute TIMESTAMP (s) of the first row of the raw file."""
    obs_time_s: F32
    """(T_obs,) float32 relative time (s) of each observed frame (first frame at 0)."""
    agent_kind: I8
    """(A,) AgentKind code per agent node."""
    agent_track_id: tuple[str, ...]
    """(A,) raw TRACK_ID per agent node."""
    agent_offsets: I32
    """(A + 1,) point offsets of each agent into ``agent_xy`` / ``agent_frame``."""
    agent_xy: F32
    """(Pa, 2) float32 observed positions (m, scene frame), time-ordered within an agent."""
    agent_frame: U8
    """(Pa,) observed frame index (0..T_obs-1) of each agent point."""
    lane_id: I64
    """(L,) map lane id per lane node, ascending."""
    lane_offsets: I32
    """(L + 1,) point offsets of each lane into ``lane_xy``."""
    lane_xy: F32
    """(Pl, 2) float32 centerline waypoints (m, scene frame), 2..max_lane_points per lane."""
    lane_turn: I8
    """(L,) TurnDirection code."""
    lane_intersection: I8
    """(L,) +1 in an intersection, -1 otherwise (FTGN's lane feature)."""
    lane_traffic_control: I8
    """(L,) +1 with traffic control, -1 otherwise."""
    future_xy: F32
    """(T_fut, 2) float32 AGENT future positions (m, scene frame); (0, 2) for the test split."""
    edge_offsets: I32
    """(T_obs + 1,) offsets of each observed frame's edges into ``edge_src`` / ``edge_dst``."""
    edge_src: I16
    """(E,) node index; each undirected edge is stored once with edge_src <= edge_dst."""
    edge_dst: I16
    """(E,) node index; pairs are sorted and unique within a frame."""
    agent_object_type: I8
    """(A,) ObjectType code per agent node (Argoverse 1: UNKNOWN, see default_track_labels)."""
    agent_category: I8
    """(A,) TrackCategory code per agent node (Argoverse 1: AGENT → FOCAL_TRACK, others
    UNSCORED_TRACK)."""
    lane_type: I8 | None = None
    """(L,) LaneType code per lane node (Argoverse 1: VEHICLE); None: not given (read as the
    Argoverse 1 defaults by :meth:`lane_labels`)."""
    lane_left_mark: I8 | None = None
    """(L,) LaneMark code of each lane's left boundary (Argoverse 1: UNKNOWN)."""
    lane_right_mark: I8 | None = None
    """(L,) LaneMark code of each lane's right boundary (Argoverse 1: UNKNOWN)."""

    def lane_labels(self) -> tuple[I8, I8, I8]:
        """(L,) lane type, left and right mark codes (Argoverse 1 defaults where not given)."""
        n = self.num_lanes
        return (
            np.full(n, LaneType.VEHICLE, np.int8) if self.lane_type is None else self.lane_type,
            np.full(n, LaneMark.UNKNOWN, np.int8)
            if self.lane_left_mark is None
            else self.lane_left_mark,
            np.full(n, LaneMark.UNKNOWN, np.int8)
            if self.lane_right_mark is None
            else self.lane_right_mark,
        )

    @property
    def num_agents(self) -> int:
        """Agent nodes of the scene (the AGENT first)."""
        return int(self.agent_kind.shape[0])

    @property
    def num_lanes(self) -> int:
        """Lane nodes of the scene."""
        return int(self.lane_id.shape[0])

    @property
    def num_nodes(self) -> int:
        """Agents plus lanes: the nodes of the temporal graph."""
        return self.num_agents + self.num_lanes

    @property
    def num_edges(self) -> int:
        """Edges of the temporal graph over all frames."""
        return int(self.edge_src.shape[0])

    def agent_points(self, k: int) -> F32:
        """The (n, 2) scene-frame points of agent ``k``, oldest first."""
        return self.agent_xy[self.agent_offsets[k] : self.agent_offsets[k + 1]]

    def lane_points(self, k: int) -> F32:
        """The (n, 2) scene-frame centerline points of lane ``k``."""
        return self.lane_xy[self.lane_offsets[k] : self.lane_offsets[k + 1]]

    def edges_at(self, t: int) -> tuple[I16, I16]:
        """(source, destination) node indices of the edges of frame ``t``."""
        lo, hi = self.edge_offsets[t], self.edge_offsets[t + 1]
        return self.edge_src[lo:hi], self.edge_dst[lo:hi]

    def to_city(self, scene_xy: npt.ArrayLike) -> F64:
        """Map (..., 2) scene-frame points back to float64 city coordinates."""
        return scene_to_city(
            np.asarray(scene_xy, np.float64), self.origin_city_xy, self.rotation_rad
        )

    def equals(self, other: SceneRecord) -> bool:
        """Field-by-field equality (arrays compared exactly, dtypes included)."""
        for f in fields(self):
            a, b = getattr(self, f.name), getattr(other, f.name)
            if isinstance(a, np.ndarray):
                if not isinstance(b, np.ndarray) or a.dtype != b.dtype or not np.array_equal(a, b):
                    return False
            elif a != b:
                return False
        return True


def rotation_matrix(angle_rad: float) -> F64:
    """The 2x2 matrix that rotates a vector by ``angle_rad`` counterclockwise."""
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    return np.array([[c, -s], [s, c]], dtype=np.float64)


def city_to_scene(city_xy: F64, origin_city_xy: F64, rotation_rad: float) -> F64:
    """(..., 2) city → scene frame, float64."""
    return (np.asarray(city_xy, np.float64) - origin_city_xy) @ rotation_matrix(rotation_rad).T


def scene_to_city(scene_xy: F64, origin_city_xy: F64, rotation_rad: float) -> F64:
    """(..., 2) scene → city frame, float64 (exact inverse of :func:`city_to_scene`)."""
    return np.asarray(scene_xy, np.float64) @ rotation_matrix(rotation_rad) + origin_city_xy
