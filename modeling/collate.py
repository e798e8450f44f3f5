"""Batch collation: scenes -> a padded :class:`~ftgn.modeling.batch.Batch` (numpy, then torch).

Layout (B scenes, N = max nodes, P = polylines of the batch, V = 19 vector slots, C = compact
vector columns, S = ceil(obs_steps / time_split_size) temporal steps, T = future steps):
every polyline is one node; polyline p of the batch is node ``polyline_node[p]`` of scene
``polyline_scene[p]``; nodes are agents first (AGENT = 0), then lanes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch.utils.data import get_worker_info

from ftgn.errors import DataError
from ftgn.modeling.batch import Batch
from ftgn.modeling.batch_vectors import batch_vectors
from ftgn.modeling.model.model_config import ModelConfig
from ftgn.pipeline.augment import AugmentParams, apply_augmentation
from ftgn.pipeline.records import F32, SceneRecord
from ftgn.pipeline.vectors import (
    AGENT_BLOCK,
    LANE_BLOCK,
    VectorSet,
    lane_attribute_values,
    vectorize,
)


@dataclass(frozen=True, eq=False)
class Sample:
    """One scene as the model sees it.

    ``vectors`` are the scene's vectors with the augmentation applied, or ``None`` where they
    are still to be made: then :func:`collate` makes the batch's vectors together, augmented
    with each one's ``augment`` (what :class:`~ftgn.modeling.data.ShardStream` yields: one pass
    instead of ~60 small numpy calls a scene; :mod:`~ftgn.modeling.batch_vectors`);
    :meth:`vectorized` makes them for one sample."""

    scene: SceneRecord
    vectors: VectorSet | None
    future_xy: F32
    """(T, 2) float32 AGENT future (m, scene frame, scaled by augmentation); (0, 2) if unknown."""
    variant: int = -1
    """Augmentation variant 0..K-1 of the cache, or -1 for the unaugmented scene."""
    augment: AugmentParams | None = None
    """The variant's parameters, applied when the vectors are made (``vectors is None``)."""
    min_vectors: int = 3
    """Polylines with fewer vectors keep their geometry under ``augment`` (the cache's
    ``min_vectors_for_offset``)."""

    def vectorized(self) -> VectorSet:
        """This sample's vectors (made, and augmented, here when ``vectors`` is None)."""
        if self.vectors is not None:
            return self.vectors
        return sample_vectors([self])[0]


def sample_vectors(samples: list[Sample]) -> list[VectorSet]:
    """Each sample's vectors: the given ones, the others made (and augmented) one by one."""
    out = []
    for s in samples:
        vectors = s.vectors
        if vectors is None:
            vectors = vectorize(s.scene)
            if s.augment is not None:
                vectors, _ = apply_augmentation(vectors, s.future_xy, s.augment, s.min_vectors)
        out.append(vectors)
    return out


def _vectors(
    samples: list[Sample], vsets: list[VectorSet], max_vectors: int, lane_attributes: bool = False
) -> tuple[np.ndarray, ...]:
    """The agent and lane blocks of the vector rows (each in polyline order), then the vectors
    of each polyline; with ``lane_attributes`` the lane rows carry the lane attribute columns
    after the compact ones."""
    counts = np.concatenate([np.diff(v.polyline_offsets) for v in vsets])
    if counts.size and (counts.min() < 1 or counts.max() > max_vectors):
        raise DataError(
            f"every polyline needs 1..{max_vectors} vectors (obs_steps - 1), "
            f"got {counts.min()}..{counts.max()}"
        )
    agents, lanes = [], []
    for s, v in zip(samples, vsets, strict=True):
        first_lane = int(v.polyline_offsets[v.num_agents])
        if v.values[:first_lane, LANE_BLOCK].any() or v.values[first_lane:, AGENT_BLOCK].any():
            raise DataError(f"scene {s.scene.scene_id}: a vector sets columns of the other "
                            "kind's block (vectorize leaves them zero)")  # fmt: skip
        agents.append(v.values[:first_lane, AGENT_BLOCK])
        lane = v.values[first_lane:, LANE_BLOCK]
        if lane_attributes:
            lane = np.concatenate([lane, lane_attribute_values(s.scene, v)[first_lane:]], axis=1)
        lanes.append(lane)
    return np.concatenate(agents), np.concatenate(lanes), counts


def _edges(samples: list[Sample], config: ModelConfig) -> tuple[np.ndarray, np.ndarray]:
    """(2, E) int16 nodes (i, j) of every edge of every frame of the batch, scene after scene,
    and (B, S) int32 edges of each step of each scene."""
    frames = samples[0].scene.edge_offsets.shape[0] - 1  # the same for all (checked before)
    offsets = np.stack([s.scene.edge_offsets for s in samples])
    per_frame = offsets[:, 1:] - offsets[:, :-1]
    per_step = np.add.reduceat(per_frame, np.arange(0, frames, config.time_split_size), axis=1)
    nodes = np.empty((2, int(offsets[:, -1].sum())), np.int16)
    np.concatenate([s.scene.edge_src for s in samples], out=nodes[0])
    np.concatenate([s.scene.edge_dst for s in samples], out=nodes[1])
    return nodes, per_step.astype(np.int32)


def _check(sample: Sample, vectors: VectorSet | None, config: ModelConfig) -> None:
    scene = sample.scene
    if scene.obs_time_s.shape[0] != config.obs_steps or scene.edge_offsets.shape[0] != (
        config.obs_steps + 1
    ):
        raise DataError(
            f"scene {scene.scene_id} has {scene.obs_time_s.shape[0]} observed frames, "
            f"the model expects obs_steps={config.obs_steps}",
            field="obs_steps",
        )
    if vectors is not None and vectors.num_polylines != scene.num_nodes:
        raise DataError(f"scene {scene.scene_id}: vectors do not match the scene's nodes")
    if sample.future_xy.shape[0] not in (0, config.future_steps):
        raise DataError(
            f"scene {scene.scene_id} has {sample.future_xy.shape[0]} future steps, "
            f"the model expects future_steps={config.future_steps}",
            field="future_steps",
        )


def collate(samples: list[Sample], config: ModelConfig) -> Batch:
    """Pad B samples into one :class:`Batch` (see the module docstring for the layout)."""
    if not samples:
        raise DataError("cannot collate an empty batch")
    if any(s.vectors is not None for s in samples):
        vsets = sample_vectors(samples)
        for s, v in zip(samples, vsets, strict=True):
            _check(s, v, config)
        agents, lanes, counts = _vectors(samples, vsets, config.max_vectors, config.lane_attributes)
    else:  # what the stream yields: the whole batch's vectors made, augmented, in one pass
        for s in samples:
            _check(s, None, config)
        agents, lanes, counts = batch_vectors(
            samples, config.max_vectors, lane_attributes=config.lane_attributes
        )
    num_agents = np.array([s.scene.num_agents for s in samples], np.int64)
    num_nodes = np.array([s.scene.num_nodes for s in samples], np.int64)
    # Polylines in batch order: scene after scene, each scene's nodes in order (_check: one
    # polyline per node).
    poly_scene = np.repeat(np.arange(len(samples)), num_nodes)
    poly_node = np.arange(poly_scene.shape[0]) - np.repeat(
        np.cumsum(num_nodes) - num_nodes, num_nodes
    )
    n = int(num_nodes.max())
    col = np.arange(n)
    node_mask = col < num_nodes[:, None]
    agent_mask = col < num_agents[:, None]
    future = np.zeros((len(samples), config.future_steps, 2), np.float32)
    has_future = np.array([s.future_xy.shape[0] > 0 for s in samples])
    for b in np.flatnonzero(has_future):
        future[b] = samples[b].future_xy
    split = config.time_split_size
    edge_nodes, edge_counts = _edges(samples, config)
    t = torch.from_numpy
    batch = Batch(
        agent_vectors=t(agents),
        lane_vectors=t(lanes),
        vector_counts=t(counts.astype(np.int64)),
        max_vectors=config.max_vectors,
        polyline_scene=t(poly_scene.astype(np.int64)),
        polyline_node=t(poly_node.astype(np.int64)),
        node_mask=t(node_mask),
        agent_mask=t(agent_mask),
        lane_mask=t(node_mask & ~agent_mask),
        num_agents=t(num_agents),
        num_nodes=t(num_nodes),
        edge_nodes=t(edge_nodes),
        edge_counts=t(edge_counts),
        step_time_s=t(np.stack([s.scene.obs_time_s[::split] for s in samples]).astype(np.float32)),
        future_xy=t(future),
        has_future=t(has_future),
        origin_city_xy=t(np.stack([s.scene.origin_city_xy for s in samples]).astype(np.float64)),
        rotation_rad=t(np.array([s.scene.rotation_rad for s in samples], np.float64)),
        variant=t(np.array([s.variant for s in samples], np.int64)),
        scene_ids=tuple(s.scene.scene_id for s in samples),
    )
    # In a DataLoader worker (as torch's default_collate checks): one shared block for the batch.
    return batch.in_shared_memory() if get_worker_info() is not None else batch
