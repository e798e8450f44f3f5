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


def lane_attribute_values(scene: SceneRecord, vectors: VectorSet) -> F32:
    """(V, 6) float32 :data:`LANE_ATTRIBUTE_LAYOUT` columns for every vector of ``vectors``
    (zero for agent vectors): appended to ``vectors.values`` when the model opts in."""
    lane_type, left, right = scene.lane_labels()
    per_lane = np.stack([
        lane_type == LaneType.BIKE, lane_type == LaneType.BUS,
        _SOLID[left], _YELLOW[left], _SOLID[right], _YELLOW[right],
    ], axis=1).astype(np.float32)  # fmt: skip
    out = np.zeros((vectors.values.shape[0], len(LANE_ATTRIBUTE_COLUMNS)), np.float32)
    first = int(vectors.polyline_offsets[vectors.num_agents])
    nvec = np.diff(scene.lane_offsets) - 1
    out[first:] = np.repeat(per_lane, nvec, axis=0)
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
        return int(self.polyline_offsets.shape[0] - 1)

    def wide(self) -> F32:
        """(V, 128) float32 DenseTNT layout."""
        out = np.zeros((self.values.shape[0], VECTOR_WIDTH), np.float32)
        out[:, VECTOR_COLUMNS] = self.values
        return out


def _segments(offsets: I32) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For polylines given by point offsets: (end point index, step index, polyline) per vector."""
    counts = np.diff(offsets)
    nvec = np.maximum(counts - 1, 0)
    poly = np.repeat(np.arange(counts.shape[0]), nvec)
    first_vec = np.cumsum(nvec) - nvec
    step = np.arange(int(nvec.sum())) - np.repeat(first_vec, nvec) + 1
    end = offsets[:-1][poly] + step
    return end, step, poly


def _agent_rows(
    xy: F32, end: np.ndarray, step: np.ndarray, time_s: np.ndarray, kind: np.ndarray,
    polyline: np.ndarray,
) -> F32:  # fmt: skip
    """Compact agent vector rows: vector k runs from point ``end[k] - 1`` to ``end[k]``."""
    rows = np.zeros((end.shape[0], len(VECTOR_COLUMNS)), np.float32)
    rows[:, AGENT_COL["start_x"]] = xy[end - 1, 0]
    rows[:, AGENT_COL["start_y"]] = xy[end - 1, 1]
    rows[:, AGENT_COL["end_x"]] = xy[end, 0]
    rows[:, AGENT_COL["end_y"]] = xy[end, 1]
    rows[:, AGENT_COL["time_s"]] = time_s
    rows[:, AGENT_COL["is_av"]] = kind == AgentKind.AV
    rows[:, AGENT_COL["is_agent"]] = kind == AgentKind.AGENT
    rows[:, AGENT_COL["is_others"]] = kind == AgentKind.OTHERS
    rows[:, AGENT_COL["polyline_index"]] = polyline
    rows[:, AGENT_COL["step_index"]] = step
    return rows


def _lane_rows(
    w: F32, end: np.ndarray, step: np.ndarray, polyline: np.ndarray,
    traffic_control: np.ndarray, turn: np.ndarray, intersection: np.ndarray,
) -> F32:  # fmt: skip
    """Compact lane vector rows (waypoints ``w``); the per-lane attributes given per vector."""
    rows = np.zeros((end.shape[0], len(VECTOR_COLUMNS)), np.float32)
    start, stop = w[end - 1], w[end]
    prepre = np.where((step >= 2)[:, None], w[np.maximum(end - 2, 0)], 2 * start - stop)
    rows[:, LANE_COL["start_x"]] = start[:, 0]
    rows[:, LANE_COL["start_y"]] = start[:, 1]
    rows[:, LANE_COL["end_x"]] = stop[:, 0]
    rows[:, LANE_COL["end_y"]] = stop[:, 1]
    rows[:, LANE_COL["prepre_x"]] = prepre[:, 0]
    rows[:, LANE_COL["prepre_y"]] = prepre[:, 1]
    rows[:, LANE_COL["lane_flag"]] = 1.0
    rows[:, LANE_COL["step_index"]] = step
    rows[:, LANE_COL["polyline_index"]] = polyline
    rows[:, LANE_COL["traffic_control"]] = traffic_control
    rows[:, LANE_COL["turn"]] = turn
    rows[:, LANE_COL["intersection"]] = intersection
    return rows


def vectorize(scene: SceneRecord) -> VectorSet:
    """Vectors of every node: consecutive observed points (agents) and waypoints (lanes)."""
    a_end, a_step, a_poly = _segments(scene.agent_offsets)
    agents = _agent_rows(
        scene.agent_xy, a_end, a_step, scene.obs_time_s[scene.agent_frame[a_end]],
        scene.agent_kind[a_poly], a_poly,
    )  # fmt: skip
    l_end, l_step, l_poly = _segments(scene.lane_offsets)
    lanes = _lane_rows(
        scene.lane_xy, l_end, l_step, scene.num_agents + l_poly,
        scene.lane_traffic_control[l_poly], scene.lane_turn[l_poly],
        scene.lane_intersection[l_poly],
    )  # fmt: skip

    nvec = np.concatenate([np.diff(scene.agent_offsets) - 1, np.diff(scene.lane_offsets) - 1])
    offsets = np.zeros(nvec.shape[0] + 1, np.int32)
    np.cumsum(nvec, out=offsets[1:])
    return VectorSet(
        values=np.concatenate([agents, lanes]),
        polyline_offsets=offsets,
        num_agents=scene.num_agents,
    )


@dataclass(frozen=True, eq=False)
class VectorBatch:
    """The vectors of several scenes in one buffer: scene after scene, each laid out as
    :func:`vectorize` lays it out (its agents' vectors, then its lanes')."""

    values: F32
    """(V, len(VECTOR_COLUMNS)) float32."""
    polyline_offsets: I32
    """(P + 1,) row offsets of every polyline of the batch (global rows)."""
    scene_nodes: I32
    """(B + 1,) polyline offsets of each scene: scene b owns polylines [s[b], s[b+1])."""
    num_agents: I32
    """(B,) agents of each scene."""

    def split(self) -> list[VectorSet]:
        """One :class:`VectorSet` per scene (views into ``values``)."""
        out = []
        for b in range(self.num_agents.shape[0]):
            p0, p1 = int(self.scene_nodes[b]), int(self.scene_nodes[b + 1])
            offsets = self.polyline_offsets[p0 : p1 + 1]
            v0, v1 = int(offsets[0]), int(offsets[-1])
            out.append(VectorSet(values=self.values[v0:v1], polyline_offsets=offsets - v0,
                                 num_agents=int(self.num_agents[b])))  # fmt: skip
        return out


def _batch_segments(
    offsets_per_scene: list[I32], rows_per_scene: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """:func:`_segments` over the polylines of several scenes at once: (global end point, step,
    global polyline, vectors of each polyline)."""
    sizes = np.array([o.shape[0] for o in offsets_per_scene], np.int64)
    cat = np.concatenate([np.zeros(0, np.int64), *offsets_per_scene]).astype(np.int64)
    # Each scene's offsets run 0..rows; shifted by the rows before it they become global, and
    # the differences across a scene boundary are dropped.
    first_row = np.cumsum(rows_per_scene) - rows_per_scene
    cat += np.repeat(first_row, sizes)
    keep = np.ones(cat.shape[0], bool)
    keep[np.cumsum(sizes) - 1] = False  # each scene's last offset starts no polyline
    starts = cat[keep]
    counts = np.diff(cat)[keep[:-1]] if cat.shape[0] else cat
    nvec = np.maximum(counts - 1, 0)
    poly = np.repeat(np.arange(counts.shape[0]), nvec)
    first_vec = np.cumsum(nvec) - nvec
    step = np.arange(int(nvec.sum())) - np.repeat(first_vec, nvec) + 1
    return starts[poly] + step, step, poly, counts - 1


def vectorize_batch(scenes: list[SceneRecord]) -> VectorBatch:
    """:func:`vectorize` of every scene, in a fixed number of numpy calls for the whole batch
    (per-scene calls cost more than the arithmetic on a few hundred vectors); the values are
    exactly those of :func:`vectorize`, scene after scene."""
    ncol = len(VECTOR_COLUMNS)
    n_scenes = len(scenes)
    num_agents = np.array([s.num_agents for s in scenes], np.int64)
    num_lanes = np.array([s.num_lanes for s in scenes], np.int64)
    a_pts = np.array([s.agent_xy.shape[0] for s in scenes], np.int64)
    l_pts = np.array([s.lane_xy.shape[0] for s in scenes], np.int64)
    a_end, a_step, a_poly, a_nvec = _batch_segments([s.agent_offsets for s in scenes], a_pts)
    l_end, l_step, l_poly, l_nvec = _batch_segments([s.lane_offsets for s in scenes], l_pts)
    a_first = np.concatenate([[0], np.cumsum(num_agents)]).astype(np.int64)
    l_first = np.concatenate([[0], np.cumsum(num_lanes)]).astype(np.int64)
    a_scene = np.repeat(np.arange(n_scenes), num_agents)[a_poly]
    l_scene = np.repeat(np.arange(n_scenes), num_lanes)[l_poly]

    xy = np.concatenate([np.zeros((0, 2), np.float32)] + [s.agent_xy for s in scenes])
    frame = np.concatenate([np.zeros(0, np.uint8)] + [s.agent_frame for s in scenes])
    steps = max((s.obs_time_s.shape[0] for s in scenes), default=0)
    obs_time = np.zeros((n_scenes, steps), np.float32)
    for b, s in enumerate(scenes):
        obs_time[b, : s.obs_time_s.shape[0]] = s.obs_time_s
    kind = np.concatenate([np.zeros(0, np.int8)] + [s.agent_kind for s in scenes])[a_poly]
    agents = _agent_rows(
        xy, a_end, a_step, obs_time[a_scene, frame[a_end]], kind, a_poly - a_first[a_scene]
    )
    w = np.concatenate([np.zeros((0, 2), np.float32)] + [s.lane_xy for s in scenes])

    def per_vector(field: str) -> np.ndarray:
        per_lane = np.concatenate([np.zeros(0, np.int8)] + [getattr(s, field) for s in scenes])
        out: np.ndarray = per_lane[l_poly]
        return out

    lanes = _lane_rows(
        w, l_end, l_step, num_agents[l_scene] + l_poly - l_first[l_scene],
        per_vector("lane_traffic_control"), per_vector("lane_turn"),
        per_vector("lane_intersection"),
    )  # fmt: skip

    # Interleave: scene b's agent vectors, then its lane vectors.
    a_vec = np.bincount(a_scene, minlength=n_scenes)
    l_vec = np.bincount(l_scene, minlength=n_scenes)
    base = np.concatenate([[0], np.cumsum(a_vec + l_vec)]).astype(np.int64)
    a_rank = np.arange(a_end.shape[0]) - np.repeat(np.cumsum(a_vec) - a_vec, a_vec)
    l_rank = np.arange(l_end.shape[0]) - np.repeat(np.cumsum(l_vec) - l_vec, l_vec)
    values = np.empty((int(base[-1]), ncol), np.float32)
    values[base[a_scene] + a_rank] = agents
    values[base[l_scene] + a_vec[l_scene] + l_rank] = lanes

    # Polylines in the same order: scene b's agents, then its lanes.
    nodes = num_agents + num_lanes
    scene_nodes = np.concatenate([[0], np.cumsum(nodes)]).astype(np.int32)
    nvec = np.empty(int(scene_nodes[-1]), np.int64)
    a_node_scene = np.repeat(np.arange(n_scenes), num_agents)
    l_node_scene = np.repeat(np.arange(n_scenes), num_lanes)
    nvec[scene_nodes[a_node_scene] + np.arange(a_nvec.shape[0]) - a_first[a_node_scene]] = a_nvec
    nvec[scene_nodes[l_node_scene] + num_agents[l_node_scene] + np.arange(l_nvec.shape[0])
         - l_first[l_node_scene]] = l_nvec  # fmt: skip
    offsets = np.zeros(nvec.shape[0] + 1, np.int32)
    np.cumsum(nvec, out=offsets[1:])
    return VectorBatch(values=values, polyline_offsets=offsets, scene_nodes=scene_nodes,
                       num_agents=num_agents.astype(np.int32))  # fmt: skip
