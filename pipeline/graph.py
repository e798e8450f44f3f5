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


def _agent_lane_pairs(
    agent_xy: F64, lane_xy: F64, lane_offsets: I32, max_dist: float
) -> tuple[np.ndarray, np.ndarray]:
    """(point index, lane index) of every point–lane pair closer than ``max_dist``."""
    n_lanes = lane_offsets.shape[0] - 1
    if n_lanes == 0 or agent_xy.shape[0] == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    counts = np.diff(lane_offsets)
    width = int(counts.max())
    lane_of_pt = np.repeat(np.arange(n_lanes), counts)
    slot = np.arange(lane_xy.shape[0]) - np.repeat(lane_offsets[:-1], counts)
    padded = np.full((n_lanes, width, 2), np.inf)
    padded[lane_of_pt, slot] = lane_xy
    lo = np.minimum.reduceat(lane_xy, lane_offsets[:-1], axis=0) - max_dist
    hi = np.maximum.reduceat(lane_xy, lane_offsets[:-1], axis=0) + max_dist
    # Coarse: point inside the lane's waypoint box grown by max_dist; exact: waypoint distance.
    px, py = agent_xy[:, 0:1], agent_xy[:, 1:2]
    cand = (px > lo[:, 0]) & (px < hi[:, 0]) & (py > lo[:, 1]) & (py < hi[:, 1])
    pi, li = np.nonzero(cand)
    if pi.size == 0:
        return pi, li
    d2 = ((padded[li] - agent_xy[pi][:, None, :]) ** 2).sum(-1)
    close = d2.min(axis=1) < max_dist * max_dist
    return pi[close], li[close]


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
    key = np.unique((frm * n_nodes + a) * n_nodes + b)
    frm_u, rest = np.divmod(key, n_nodes * n_nodes)
    src_u, dst_u = np.divmod(rest, n_nodes)
    offsets = np.searchsorted(frm_u, np.arange(config.obs_steps + 1)).astype(np.int32)
    if n_nodes > np.iinfo(np.int16).max:
        raise ValueError(f"{n_nodes} nodes exceed the int16 edge index")
    return offsets, src_u.astype(np.int16), dst_u.astype(np.int16)
