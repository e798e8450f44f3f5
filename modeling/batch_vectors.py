"""A batch's vectors in one pass: every vector row of every scene, polyline after polyline.

What :func:`~ftgn.pipeline.vectors.vectorize`, then
:func:`~ftgn.pipeline.augment.apply_augmentation` of each scene, then padding give, in a fixed
number of numpy calls for the whole batch (per-scene calls cost more than the arithmetic on a few
hundred vectors): the augmentation is applied to the *points* (scale and offset of a polyline
are the same for all of its points, and the start and end of each vector are two of them, so
the same float32 product and sum per value). An agent vector sets only the agent columns of
its row and a lane vector only the lane columns, so the rows are made as two narrow blocks
(``AGENT_BLOCK``, ``LANE_BLOCK``), each already in the batch's polyline order, and nothing is
padded here: ``collate`` ships the blocks with each polyline's vector count and the (P, V, C)
layout is made where the batch is used (``Batch.vectors``): a loader worker moves ~20% of the
padded bytes of a dense batch. An earlier batched path made per-scene vector sets first and
copied a dense batch's ~10 MB of values four times (interleave, augment, split, concatenate).
Tests check that both ways give the same batch, augmented or not, for any batch mix.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Protocol

import numpy as np

from ftgn.errors import DataError
from ftgn.pipeline.augment import AugmentParams
from ftgn.pipeline.records import F32, I32, SceneRecord

# The segments and row builders of vectorize itself, so that the layout lives in one place.
from ftgn.pipeline.vectors import (
    LANE_ATTRIBUTE_COLUMNS,
    agent_block,
    lane_attribute_table,
    lane_block,
    segment_index,
)


class _Unmade(Protocol):
    """What is read of a sample whose vectors are still to be made (``collate.Sample``)."""

    @property
    def scene(self) -> SceneRecord: ...
    @property
    def augment(self) -> AugmentParams | None: ...
    @property
    def min_vectors(self) -> int: ...


def _cat(parts: Sequence[np.ndarray], empty: np.ndarray) -> np.ndarray:
    return np.concatenate([empty, *parts])


def _polylines(
    offsets: Sequence[I32], points: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """:func:`~ftgn.pipeline.vectors.segment_index` over the polylines of several scenes (point
    offsets per scene, points per scene): (global end point of each vector, its step 1.., its
    global polyline, points per polyline)."""
    sizes = np.array([o.shape[0] for o in offsets], np.int64)
    # Each scene's offsets shifted by the points before it; a scene's last offset is the next
    # one's first, so dropping it leaves the offsets of the batch's polylines.
    cat = _cat(offsets, np.zeros(0, np.int32)).astype(np.int64)
    cat += np.repeat(np.cumsum(points) - points, sizes)
    batch = np.delete(cat, np.cumsum(sizes)[:-1] - 1).astype(np.int32)  # a batch's points
    end, step, poly = segment_index(batch)
    return end, step, poly, np.diff(batch)


def _augmented(xy: F32, points: np.ndarray, ok: np.ndarray, scale: F32, offset: F32) -> F32:
    """``xy`` with the points of each eligible polyline (``ok``; ``points`` per polyline) scaled
    by its ``scale`` and shifted by its ``offset``; the other points as they are."""
    moved = xy * np.repeat(scale, points)[:, None] + np.repeat(offset, points, axis=0)
    return np.where(np.repeat(ok, points)[:, None], moved, xy)


def batch_vectors(
    samples: Sequence[_Unmade], max_vectors: int, *, lane_attributes: bool = False
) -> tuple[F32, F32, np.ndarray]:
    """The vectors of ``samples``, each sample's augmentation applied: (Ra, |AGENT_BLOCK|) rows
    of the agent vectors and (Rl, |LANE_BLOCK|) rows of the lane vectors, each in the batch's
    polyline order (scene after scene, agents first), then the vectors of each of the P
    polylines. With ``lane_attributes`` the lane rows carry the lane attribute columns
    after the compact ones. Every polyline needs 1..``max_vectors`` vectors."""
    scenes = [s.scene for s in samples]
    b_total = len(scenes)
    num_agents = np.array([s.num_agents for s in scenes], np.int64)
    num_lanes = np.array([s.num_lanes for s in scenes], np.int64)
    nodes = num_agents + num_lanes
    node_first = np.cumsum(nodes) - nodes
    a_pts = np.array([s.agent_xy.shape[0] for s in scenes], np.int64)
    l_pts = np.array([s.lane_xy.shape[0] for s in scenes], np.int64)
    a_end, a_step, a_poly, a_points = _polylines([s.agent_offsets for s in scenes], a_pts)
    l_end, l_step, l_poly, l_points = _polylines([s.lane_offsets for s in scenes], l_pts)
    a_nvec, l_nvec = a_points - 1, l_points - 1
    a_scene_of = np.repeat(np.arange(b_total), num_agents)  # per agent polyline
    l_scene_of = np.repeat(np.arange(b_total), num_lanes)
    a_local = np.arange(a_nvec.shape[0]) - np.repeat(np.cumsum(num_agents) - num_agents, num_agents)
    l_local = np.arange(l_nvec.shape[0]) - np.repeat(np.cumsum(num_lanes) - num_lanes, num_lanes)
    a_node = node_first[a_scene_of] + a_local  # polyline of the batch (scene order, agents first)
    l_node = node_first[l_scene_of] + num_agents[l_scene_of] + l_local

    nvec = np.empty(int(nodes.sum()), np.int64)
    nvec[a_node], nvec[l_node] = a_nvec, l_nvec
    if nvec.size and (nvec.min() < 1 or nvec.max() > max_vectors):
        raise DataError(
            f"every polyline needs 1..{max_vectors} vectors (obs_steps - 1), "
            f"got {nvec.min()}..{nvec.max()}"
        )

    xy = _cat([s.agent_xy for s in scenes], np.zeros((0, 2), np.float32))
    w = _cat([s.lane_xy for s in scenes], np.zeros((0, 2), np.float32))
    xy_out, w_out = xy, w
    params = [s.augment for s in samples]
    if any(p is not None for p in params):
        has = np.array([p is not None for p in params], bool)
        scale = np.array([1.0 if p is None else p.scale for p in params], np.float32)
        node_offset = _cat(
            [np.zeros((int(n), 2), np.float32) if p is None else p.offsets
             for p, n in zip(params, nodes, strict=True)],
            np.zeros((0, 2), np.float32),
        ).astype(np.float32)  # fmt: skip
        min_vec = np.array([s.min_vectors for s in samples], np.int64)
        a_ok = has[a_scene_of] & (a_nvec >= min_vec[a_scene_of])
        l_ok = has[l_scene_of] & (l_nvec >= min_vec[l_scene_of])
        xy_out = _augmented(xy, a_points, a_ok, scale[a_scene_of], node_offset[a_node])
        w_out = _augmented(w, l_points, l_ok, scale[l_scene_of], node_offset[l_node])

    frame = _cat([s.agent_frame for s in scenes], np.zeros(0, np.uint8))
    steps = max((s.obs_time_s.shape[0] for s in scenes), default=0)
    obs_time = np.zeros((b_total, steps), np.float32)
    for b, s in enumerate(scenes):
        obs_time[b, : s.obs_time_s.shape[0]] = s.obs_time_s
    kind = _cat([s.agent_kind for s in scenes], np.zeros(0, np.int8))
    a_vec_scene = a_scene_of[a_poly]
    agents = agent_block(
        xy_out, a_end, a_step, obs_time[a_vec_scene, frame[a_end]], kind[a_poly], a_local[a_poly]
    )
    l_vec_scene = l_scene_of[l_poly]

    def per_vector(field: str) -> np.ndarray:
        per_lane = _cat([getattr(s, field) for s in scenes], np.zeros(0, np.int8))
        out: np.ndarray = per_lane[l_poly]
        return out

    lanes = lane_block(
        w, l_end, l_step, num_agents[l_vec_scene] + l_local[l_poly],
        per_vector("lane_traffic_control"), per_vector("lane_turn"),
        per_vector("lane_intersection"), moved=None if w_out is w else w_out,
    )  # fmt: skip

    if lane_attributes:
        per_lane = _cat([lane_attribute_table(s) for s in scenes],
                        np.zeros((0, len(LANE_ATTRIBUTE_COLUMNS)), np.float32))  # fmt: skip
        lanes = np.concatenate([lanes, per_lane[l_poly]], axis=1)
    return agents, lanes, nvec
