"""VectorNet-style vectorization of a scene's polylines (FTGN_SPEC §1.2, §1.4).

The model's input row is DenseTNT's 128-wide vector, but only 22 of its columns are ever non-zero.
:func:`vectorize` returns just those columns (``VectorSet.values``) together with the 128-wide
column each one belongs to (:data:`VECTOR_COLUMNS`), so a consumer can scatter them into the wide
layout (``wide[:, VECTOR_COLUMNS] = values``) or multiply by the matching slice of a weight matrix.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ftgn.pipeline.records import F32, I32, AgentKind, LaneMark, LaneType, SceneRecord

VECTOR_WIDTH = 128
"""Width of DenseTNT's vector row."""

# name -> column of the 128-wide row. Agent columns first, then lane columns (FTGN_SPEC §1.4).
AGENT_LAYOUT: dict[str, int] = {
    "start_x": 0,
    "start_y": 1,
    "end_x": 2,
    "end_y": 3,
    "time_s": 4,
    "is_av": 5,
    "is_agent": 6,
    "is_others": 7,
    "polyline_index": 8,
    "step_index": 9,
}
LANE_LAYOUT: dict[str, int] = {
    "prepre_y": 110, "prepre_x": 111, "intersection": 118, "turn": 119, "traffic_control": 120,
    "polyline_index": 121, "step_index": 122, "lane_flag": 123, "end_y": 124, "end_x": 125,
    "start_y": 126, "start_x": 127,
}  # fmt: skip
VECTOR_COLUMNS: tuple[int, ...] = tuple(AGENT_LAYOUT.values()) + tuple(LANE_LAYOUT.values())
"""128-wide column of each compact column, in compact order."""
_COL = {col: i for i, col in enumerate(VECTOR_COLUMNS)}
AGENT_COL = {name: _COL[c] for name, c in AGENT_LAYOUT.items()}
"""agent feature name -> compact column."""
LANE_COL = {name: _COL[c] for name, c in LANE_LAYOUT.items()}
"""lane feature name -> compact column."""
AGENT_BLOCK = slice(0, len(AGENT_LAYOUT))
"""The compact columns an agent vector can set (the lane columns of its row are zero)."""
LANE_BLOCK = slice(len(AGENT_LAYOUT), len(VECTOR_COLUMNS))
"""The compact columns a lane vector can set (the agent columns of its row are zero)."""


LANE_ATTRIBUTE_LAYOUT: dict[str, int] = {
    "is_bike": 112, "is_bus": 113, "left_solid": 114, "left_yellow": 115, "right_solid": 116,
    "right_yellow": 117,
}  # fmt: skip
"""Opt-in lane attributes (``ModelConfig.lane_attributes``) -> their column of the 128-wide row:
columns that are zero in DenseTNT's layout, so the default model's inputs stay the official ones.
A mark is *solid* when its type has a solid line, *yellow* when it is yellow (AV2's mark names)."""
LANE_ATTRIBUTE_COLUMNS: tuple[int, ...] = tuple(LANE_ATTRIBUTE_LAYOUT.values())
_SOLID = np.array(["SOLID" in m.name for m in LaneMark], np.float32)
_YELLOW = np.array(["YELLOW" in m.name for m in LaneMark], np.float32)


def lane_attribute_table(scene: SceneRecord) -> F32:
    """(L, 6) float32 :data:`LANE_ATTRIBUTE_LAYOUT` columns of each lane of ``scene``."""
    lane_type, left, right = scene.lane_labels()
    return np.stack([
        lane_type == LaneType.BIKE, lane_type == LaneType.BUS,
        _SOLID[left], _YELLOW[left], _SOLID[right], _YELLOW[right],
    ], axis=1).astype(np.float32)  # fmt: skip


def lane_attribute_values(scene: SceneRecord, vectors: VectorSet) -> F32:
    """(V, 6) float32 :data:`LANE_ATTRIBUTE_LAYOUT` columns for every vector of ``vectors``
    (zero for agent vectors): appended to ``vectors.values`` when the model opts in."""
    out = np.zeros((vectors.values.shape[0], len(LANE_ATTRIBUTE_COLUMNS)), np.float32)
    first = int(vectors.polyline_offsets[vectors.num_agents])
    nvec = np.diff(scene.lane_offsets) - 1
    out[first:] = np.repeat(lane_attribute_table(scene), nvec, axis=0)
    return out


@dataclass(frozen=True, eq=False)
class VectorSet:
    """All vectors of one scene, polyline after polyline (agents first, then lanes)."""

    values: F32
    """(V, len(VECTOR_COLUMNS)) float32 compact vector features."""
    polyline_offsets: I32
    """(N + 1,) row offsets of each node's vectors; node k owns rows [off[k], off[k+1])."""
    num_agents: int

    @property
    def num_polylines(self) -> int:
        """Polylines (agents, then lanes) in the set."""
        return int(self.polyline_offsets.shape[0] - 1)

    def wide(self) -> F32:
        """(V, 128) float32 DenseTNT layout."""
        out = np.zeros((self.values.shape[0], VECTOR_WIDTH), np.float32)
        out[:, VECTOR_COLUMNS] = self.values
        return out


def segment_index(offsets: I32) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For polylines given by point offsets: (end point index, step index, polyline) per vector."""
    counts = np.diff(offsets)
    nvec = np.maximum(counts - 1, 0)
    poly = np.repeat(np.arange(counts.shape[0]), nvec)
    first_vec = np.cumsum(nvec) - nvec
    step = np.arange(int(nvec.sum())) - np.repeat(first_vec, nvec) + 1
    end = offsets[:-1][poly] + step
    return end, step, poly


def _points(xy: F32, index: np.ndarray) -> F32:
    """``xy[index]`` for (n, 2) float32 points, gathered as 8-byte items: numpy's row gather of
    a two-column array is ~10x slower than a 1-D gather."""
    pairs = np.ascontiguousarray(xy).view(np.int64).reshape(-1)
    out: F32 = pairs[index].view(np.float32).reshape(-1, 2)
    return out


def agent_block(
    xy: F32, end: np.ndarray, step: np.ndarray, time_s: np.ndarray, kind: np.ndarray,
    polyline: np.ndarray,
) -> F32:  # fmt: skip
    """The :data:`AGENT_BLOCK` columns of agent vector rows: vector k runs from point
    ``end[k] - 1`` to ``end[k]``."""
    rows = np.zeros((end.shape[0], AGENT_BLOCK.stop - AGENT_BLOCK.start), np.float32)
    col = {name: c - AGENT_BLOCK.start for name, c in AGENT_COL.items()}
    start, stop = _points(xy, end - 1), _points(xy, end)
    rows[:, col["start_x"]] = start[:, 0]
    rows[:, col["start_y"]] = start[:, 1]
    rows[:, col["end_x"]] = stop[:, 0]
    rows[:, col["end_y"]] = stop[:, 1]
    rows[:, col["time_s"]] = time_s
    rows[:, col["is_av"]] = kind == AgentKind.AV
    rows[:, col["is_agent"]] = kind == AgentKind.AGENT
    rows[:, col["is_others"]] = kind == AgentKind.OTHERS
    rows[:, col["polyline_index"]] = polyline
    rows[:, col["step_index"]] = step
    return rows


def lane_block(
    w: F32, end: np.ndarray, step: np.ndarray, polyline: np.ndarray,
    traffic_control: np.ndarray, turn: np.ndarray, intersection: np.ndarray,
    moved: F32 | None = None,
) -> F32:  # fmt: skip
    """The :data:`LANE_BLOCK` columns of lane vector rows (waypoints ``w``); the per-lane
    attributes given per vector. With ``moved`` (augmented waypoints) the start and end points
    are read from it, the pre-pre point still from ``w``: the reference implementation augments
    only the former."""
    rows = np.zeros((end.shape[0], LANE_BLOCK.stop - LANE_BLOCK.start), np.float32)
    col = {name: c - LANE_BLOCK.start for name, c in LANE_COL.items()}
    start, stop = _points(w, end - 1), _points(w, end)
    prepre = np.where((step >= 2)[:, None], _points(w, np.maximum(end - 2, 0)), 2 * start - stop)
    if moved is not None:
        start, stop = _points(moved, end - 1), _points(moved, end)
    rows[:, col["start_x"]] = start[:, 0]
    rows[:, col["start_y"]] = start[:, 1]
    rows[:, col["end_x"]] = stop[:, 0]
    rows[:, col["end_y"]] = stop[:, 1]
    rows[:, col["prepre_x"]] = prepre[:, 0]
    rows[:, col["prepre_y"]] = prepre[:, 1]
    rows[:, col["lane_flag"]] = 1.0
    rows[:, col["step_index"]] = step
    rows[:, col["polyline_index"]] = polyline
    rows[:, col["traffic_control"]] = traffic_control
    rows[:, col["turn"]] = turn
    rows[:, col["intersection"]] = intersection
    return rows


def vectorize(scene: SceneRecord) -> VectorSet:
    """Vectors of every node: consecutive observed points (agents) and waypoints (lanes)."""
    a_end, a_step, a_poly = segment_index(scene.agent_offsets)
    agents = agent_block(
        scene.agent_xy, a_end, a_step, scene.obs_time_s[scene.agent_frame[a_end]],
        scene.agent_kind[a_poly], a_poly,
    )  # fmt: skip
    l_end, l_step, l_poly = segment_index(scene.lane_offsets)
    lanes = lane_block(
        scene.lane_xy, l_end, l_step, scene.num_agents + l_poly,
        scene.lane_traffic_control[l_poly], scene.lane_turn[l_poly],
        scene.lane_intersection[l_poly],
    )  # fmt: skip

    nvec = np.concatenate([np.diff(scene.agent_offsets) - 1, np.diff(scene.lane_offsets) - 1])
    offsets = np.zeros(nvec.shape[0] + 1, np.int32)
    np.cumsum(nvec, out=offsets[1:])
    values = np.zeros((agents.shape[0] + lanes.shape[0], len(VECTOR_COLUMNS)), np.float32)
    values[: agents.shape[0], AGENT_BLOCK] = agents
    values[agents.shape[0] :, LANE_BLOCK] = lanes
    return VectorSet(values=values, polyline_offsets=offsets, num_agents=scene.num_agents)
