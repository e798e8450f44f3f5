"""Per-timestamp temporal adjacency of the scene graph (FTGN_SPEC §1.6).

At each observed frame t the undirected edge set holds:
- the AGENT's self-loop and AGENT–j for every agent j observed at t;
- agent k–lane l when k is observed at t strictly closer than ``edge_distance_m`` to one of l's
  waypoints (Euclidean, scene frame, unaugmented geometry).
No lane–lane edges and no other agent–agent edges. Each edge is stored once as (src <= dst),
sorted and unique within its frame; consumers symmetrize.
"""

from __future__ import annotations

import numpy as np

from ftgn.pipeline.config import SceneConfig
from ftgn.pipeline.records import F64, I16, I32, U8


def _sorted_unique(values: np.ndarray) -> np.ndarray:
    """``np.unique`` of a 1-D integer array by sort and neighbour compare (numpy 2's hashing
    ``np.unique`` is ~8x slower on the few thousand keys of a scene)."""
    out = np.sort(values)
    if out.shape[0] < 2:
        return out
    keep = np.empty(out.shape[0], bool)
    keep[0] = True
    np.not_equal(out[1:], out[:-1], out=keep[1:])
    return out[keep]


def _agent_lane_pairs(
    agent_xy: F64, lane_xy: F64, lane_offsets: I32, max_dist: float
) -> tuple[np.ndarray, np.ndarray]:
    """(point index, lane index) of every point–lane pair closer than ``max_dist`` (a pair may
    repeat, once per close waypoint of the lane).

    A grid of cells a little wider than ``max_dist``: a waypoint closer than that to a point lies
    in the point's cell or one of the 8 around it, which are 3 runs of consecutive cell keys (one
    per column), so two binary searches over the sorted waypoint keys find every candidate. The
    exact test, ``dx**2 + dy**2 < max_dist**2`` in float64, decides.
    """
    n_lanes = lane_offsets.shape[0] - 1
    if n_lanes == 0 or agent_xy.shape[0] == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    # 1 % wider than max_dist, so rounding in the division can never skip a neighbour cell.
    cell = 1.01 * max_dist
    w_cell = np.floor(lane_xy / cell).astype(np.int64)
    p_cell = np.floor(agent_xy / cell).astype(np.int64)
    low = np.minimum(w_cell.min(0), p_cell.min(0)) - 1
    w_cell -= low
    p_cell -= low
    span = int(max(w_cell[:, 1].max(), p_cell[:, 1].max())) + 2
    w_key = w_cell[:, 0] * span + w_cell[:, 1]
    order = np.argsort(w_key, kind="stable")
    sorted_key = w_key[order]
    # (P, 3): the key of the middle cell of each neighbouring column; its run is key-1..key+1.
    mid = (p_cell[:, :1] + np.array([-1, 0, 1])) * span + p_cell[:, 1:]
    first = np.searchsorted(sorted_key, mid - 1, "left").ravel()
    count = np.searchsorted(sorted_key, mid + 1, "right").ravel() - first
    pi = np.repeat(np.arange(agent_xy.shape[0]), 3)
    pi = np.repeat(pi, count)
    # position first[q] + k of the k-th candidate of query q
    wi = order[np.arange(pi.shape[0]) + np.repeat(first - (np.cumsum(count) - count), count)]
    d2 = ((lane_xy[wi] - agent_xy[pi]) ** 2).sum(-1)
    close = d2 < max_dist * max_dist
    lane_of_pt = np.repeat(np.arange(n_lanes), np.diff(lane_offsets))
    return pi[close], lane_of_pt[wi[close]]


def temporal_edges(
    agent_xy: F64,
    agent_offsets: I32,
    agent_frame: U8,
    lane_xy: F64,
    lane_offsets: I32,
    config: SceneConfig,
) -> tuple[I32, I16, I16]:
    """Sparse per-frame edges of a scene: ``(edge_offsets (T_obs+1,), src (E,), dst (E,))``."""
    n_agents = agent_offsets.shape[0] - 1
    n_nodes = n_agents + lane_offsets.shape[0] - 1
    agent_of_pt = np.repeat(np.arange(n_agents), np.diff(agent_offsets))
    frames = agent_frame.astype(np.int64)

    pi, li = _agent_lane_pairs(agent_xy, lane_xy, lane_offsets, config.edge_distance_m)
    # AGENT (node 0) to every agent present at t, itself included.
    src = np.concatenate([np.zeros(agent_of_pt.shape[0], np.int64), agent_of_pt[pi]])
    dst = np.concatenate([agent_of_pt, n_agents + li])
    frm = np.concatenate([frames, frames[pi]])
    a, b = np.minimum(src, dst), np.maximum(src, dst)
    key = _sorted_unique((frm * n_nodes + a) * n_nodes + b)
    frm_u, rest = np.divmod(key, n_nodes * n_nodes)
    src_u, dst_u = np.divmod(rest, n_nodes)
    offsets = np.searchsorted(frm_u, np.arange(config.obs_steps + 1)).astype(np.int32)
    if n_nodes > np.iinfo(np.int16).max:
        raise ValueError(f"{n_nodes} nodes exceed the int16 edge index")
    return offsets, src_u.astype(np.int16), dst_u.astype(np.int16)
