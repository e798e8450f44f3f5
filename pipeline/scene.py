"""Scene building: one pure function per stage (FTGN_SPEC §1).

A format's reader (``InputFormat.read_raw``, :mod:`ftgn.pipeline.inputs`) → :func:`normalize` →
:func:`select_lanes` → :func:`temporal_edges` → :class:`SceneRecord`;
:func:`ftgn.pipeline.vectors.vectorize` turns a record into vectors. These stages know no file
format: they take a validated :class:`RawSequence` and a :class:`LaneIndex`, and every count and
threshold from the :class:`SceneConfig`. The record stores points, not vectors: the vectors are a
cheap, exact function of the points, and storing points halves the cache.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ftgn.pipeline.config import SceneConfig
from ftgn.pipeline.graph import temporal_edges
from ftgn.pipeline.maps import LaneIndex
from ftgn.pipeline.records import (
    F32,
    F64,
    I8,
    I32,
    I64,
    U8,
    RawSequence,
    SceneRecord,
    city_to_scene,
)


@dataclass(frozen=True, eq=False)
class NormalizedSequence:
    """The kept agents of a sequence in the scene frame, plus the transform that made it."""

    sequence_id: str
    city: str
    start_timestamp_s: float
    origin_city_xy: F64
    """(2,) AGENT position at the last observed frame (city frame, m)."""
    rotation_rad: float
    obs_time_s: F32
    """(T_obs,) relative time of each observed frame (s)."""
    agent_kind: I8
    agent_track_id: tuple[str, ...]
    agent_object_type: I8
    """(A,) ObjectType code of each kept agent."""
    agent_category: I8
    """(A,) TrackCategory code of each kept agent."""
    agent_offsets: I32
    agent_city_xy: F64
    """(Pa, 2) observed points of the kept agents, city frame (the lane query runs there)."""
    agent_xy: F64
    """(Pa, 2) the same points in the scene frame, float64."""
    agent_frame: U8
    future_xy: F64
    """(T_fut, 2) AGENT future in the scene frame."""


@dataclass(frozen=True, eq=False)
class SelectedLanes:
    """Lanes of one scene, ascending lane id, centerlines in the scene frame."""

    lane_id: I64
    offsets: I32
    xy: F64
    turn: I8
    intersection: I8
    traffic_control: I8
    lane_type: I8
    left_mark: I8
    right_mark: I8


def heading_rotation(agent_obs_xy: F64, heading_points: int) -> float:
    """alpha = pi/2 - atan2(d): d is the mean 2-step displacement over the last points.

    For h points p_0..p_{h-1} the mean of (p_{i+2} - p_i) telescopes to
    (p_{h-2} + p_{h-1} - p_0 - p_1) / (h - 2). A standing AGENT (d = 0) gets alpha = pi/2.
    """
    p = agent_obs_xy[-heading_points:]
    d = (p[-2] + p[-1] - p[0] - p[1]) / (heading_points - 2)
    return float(np.pi / 2 - np.arctan2(d[1], d[0]))


def normalize(raw: RawSequence, config: SceneConfig) -> NormalizedSequence:
    """Centre on the AGENT's last observed point, rotate its heading to +y, keep agents with ≥ 2
    observed points (AGENT, AV, then OTHERS by first appearance)."""
    obs = config.obs_steps
    agent_rows = slice(raw.track_offsets[0], raw.track_offsets[1])
    agent_city = raw.city_xy[agent_rows]  # the AGENT has a row at every frame, in order
    origin = agent_city[obs - 1].copy()
    alpha = heading_rotation(agent_city[:obs], config.heading_points)

    observed = raw.frame < obs
    track_of_row = np.repeat(np.arange(len(raw.track_ids)), np.diff(raw.track_offsets))
    n_obs = np.bincount(track_of_row[observed], minlength=len(raw.track_ids))
    keep_track = n_obs >= 2
    keep_row = observed & keep_track[track_of_row]
    kept = np.flatnonzero(keep_track)
    offsets = np.zeros(kept.shape[0] + 1, np.int32)
    np.cumsum(n_obs[kept], out=offsets[1:])
    city_xy = raw.city_xy[keep_row]
    future_city = agent_city[obs : obs + config.future_steps]
    object_type, category = raw.track_labels()
    return NormalizedSequence(
        sequence_id=raw.sequence_id,
        city=raw.city,
        start_timestamp_s=raw.start_timestamp_s,
        origin_city_xy=origin,
        rotation_rad=alpha,
        obs_time_s=raw.frame_time_s[:obs].astype(np.float32),
        agent_kind=raw.track_kind[kept],
        agent_track_id=tuple(raw.track_ids[i] for i in kept),
        agent_object_type=object_type[kept].astype(np.int8),
        agent_category=category[kept].astype(np.int8),
        agent_offsets=offsets,
        agent_city_xy=city_xy,
        agent_xy=city_to_scene(city_xy, origin, alpha),
        agent_frame=raw.frame[keep_row].astype(np.uint8),
        future_xy=city_to_scene(future_city, origin, alpha).reshape(-1, 2),
    )


def select_lanes(seq: NormalizedSequence, index: LaneIndex, config: SceneConfig) -> SelectedLanes:
    """Lanes whose box overlaps the ±R square around the query points (FTGN_SPEC §1.3)."""
    if config.lane_query == "agent":
        query = seq.agent_city_xy[seq.agent_offsets[0] : seq.agent_offsets[1]]
    else:
        query = seq.agent_city_xy
    rows = index.query(query, config.lane_query_radius_m)
    t = index.table
    starts, stops = t.centerline_offsets[rows], t.centerline_offsets[rows + 1]
    counts = stops - starts
    offsets = np.zeros(rows.shape[0] + 1, np.int32)
    np.cumsum(counts, out=offsets[1:])
    point_rows = np.repeat(starts - offsets[:-1], counts) + np.arange(int(counts.sum()))
    city_xy = t.centerline_xy[point_rows]
    lane_type, left_mark, right_mark = t.lane_labels()
    return SelectedLanes(
        lane_id=t.lane_id[rows],
        offsets=offsets,
        xy=city_to_scene(city_xy, seq.origin_city_xy, seq.rotation_rad).reshape(-1, 2),
        turn=t.turn_direction[rows],
        intersection=np.where(t.is_intersection[rows], 1, -1).astype(np.int8),
        traffic_control=np.where(t.has_traffic_control[rows], 1, -1).astype(np.int8),
        lane_type=lane_type[rows],
        left_mark=left_mark[rows],
        right_mark=right_mark[rows],
    )


def build_scene(raw: RawSequence, index: LaneIndex, split: str, config: SceneConfig) -> SceneRecord:
    """The whole chain for one validated sequence."""
    cfg = config.for_split(split)
    seq = normalize(raw, cfg)
    lanes = select_lanes(seq, index, cfg)
    edge_offsets, src, dst = temporal_edges(
        seq.agent_xy, seq.agent_offsets, seq.agent_frame, lanes.xy, lanes.offsets, cfg
    )
    return SceneRecord(
        scene_id=seq.sequence_id,
        split=split,
        city=seq.city,
        origin_city_xy=seq.origin_city_xy,
        rotation_rad=seq.rotation_rad,
        start_timestamp_s=seq.start_timestamp_s,
        obs_time_s=seq.obs_time_s,
        agent_kind=seq.agent_kind,
        agent_track_id=seq.agent_track_id,
        agent_offsets=seq.agent_offsets,
        agent_xy=seq.agent_xy.astype(np.float32),
        agent_frame=seq.agent_frame,
        lane_id=lanes.lane_id,
        lane_offsets=lanes.offsets,
        lane_xy=lanes.xy.astype(np.float32),
        lane_turn=lanes.turn,
        lane_intersection=lanes.intersection,
        lane_traffic_control=lanes.traffic_control,
        future_xy=seq.future_xy.astype(np.float32),
        edge_offsets=edge_offsets,
        edge_src=src,
        edge_dst=dst,
        agent_object_type=seq.agent_object_type,
        agent_category=seq.agent_category,
        lane_type=lanes.lane_type,
        lane_left_mark=lanes.left_mark,
        lane_right_mark=lanes.right_mark,
    )
