"""Batch collation: placement of vectors and nodes, step adjacency, times, futures, errors."""

from __future__ import annotations

import dataclasses
import math
from typing import cast

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from scene_factory import make_sample, make_scene

from ftgn.errors import DataError
from ftgn.modeling.collate import Sample, collate
from ftgn.modeling.model import ModelConfig
from ftgn.pipeline.augment import AugmentParams, apply_augmentation
from ftgn.pipeline.vectors import VectorSet, vectorize

CONFIG = ModelConfig()


@pytest.fixture(scope="module")
def samples() -> list[Sample]:
    rng = np.random.default_rng(7)
    sizes = [(1, 1), (4, 6), (2, 3), (6, 9)]
    return [
        make_sample(rng, num_agents=a, num_lanes=lanes, scene_id=f"s{i}")
        for i, (a, lanes) in enumerate(sizes)
    ]


def test_shapes_and_masks(samples: list[Sample]) -> None:
    batch = collate(samples, CONFIG)
    b, n = len(samples), max(s.scene.num_nodes for s in samples)
    p = sum(s.scene.num_nodes for s in samples)
    assert batch.vectors.shape == (p, 19, len(cast(VectorSet, samples[0].vectors).values[0]))
    assert batch.vectors.dtype == torch.float32
    assert batch.vector_mask.shape == (p, 19)
    assert batch.node_mask.shape == batch.agent_mask.shape == batch.lane_mask.shape == (b, n)
    assert batch.adjacency.shape == (b, 10, n, n) and batch.adjacency.dtype == torch.bool
    assert batch.step_time_s.shape == (b, 10)
    assert batch.future_xy.shape == (b, 30, 2)
    assert batch.origin_city_xy.dtype == torch.float64 and batch.rotation_rad.dtype == torch.float64
    assert batch.scene_ids == ("s0", "s1", "s2", "s3")
    for i, s in enumerate(samples):
        a, nn_ = s.scene.num_agents, s.scene.num_nodes
        assert batch.num_agents[i] == a and batch.num_nodes[i] == nn_
        assert batch.agent_mask[i].tolist() == [k < a for k in range(n)]
        assert batch.lane_mask[i].tolist() == [a <= k < nn_ for k in range(n)]
        assert batch.node_mask[i].tolist() == [k < nn_ for k in range(n)]


def test_vectors_round_trip(samples: list[Sample]) -> None:
    batch = collate(samples, CONFIG)
    vec, mask = batch.vectors.numpy(), batch.vector_mask.numpy()
    scene_of, node_of = batch.polyline_scene.numpy(), batch.polyline_node.numpy()
    for p in range(vec.shape[0]):
        vs = samples[scene_of[p]].vectorized()
        lo, hi = vs.polyline_offsets[node_of[p]], vs.polyline_offsets[node_of[p] + 1]
        count = hi - lo
        assert mask[p].tolist() == [j < count for j in range(19)]
        np.testing.assert_array_equal(vec[p, :count], vs.values[lo:hi])
        assert not vec[p, count:].any()
    # Polylines of a scene are its nodes in order.
    for b, s in enumerate(samples):
        assert node_of[scene_of == b].tolist() == list(range(s.scene.num_nodes))


@pytest.mark.parametrize("split", [1, 2, 3, 20])
def test_adjacency_is_the_union_of_each_window(samples: list[Sample], split: int) -> None:
    config = dataclasses.replace(CONFIG, time_split_size=split)
    batch = collate(samples, config)
    steps = math.ceil(20 / split)
    assert batch.adjacency.shape[1] == steps
    adj = batch.adjacency.numpy()
    for b, s in enumerate(samples):
        for step in range(steps):
            want = np.zeros(adj.shape[2:], bool)
            for frame in range(step * split, min((step + 1) * split, 20)):
                src, dst = s.scene.edges_at(frame)
                want[src, dst] = want[dst, src] = True
            np.testing.assert_array_equal(adj[b, step], want)
            assert adj[b, step, 0, 0]  # the AGENT's self-loop
        np.testing.assert_array_equal(
            batch.step_time_s[b].numpy(), s.scene.obs_time_s[::split][:steps]
        )
    assert (adj == adj.transpose(0, 1, 3, 2)).all()
    pad = ~batch.node_mask.numpy()
    # any() over some axes: an array (numpy's stubs say a bool or an array).
    assert (
        not cast(np.ndarray, adj.any(axis=(1, 2)))[pad].any()
        and not cast(np.ndarray, adj.any(axis=(1, 3)))[pad].any()
    )


def test_future_and_frames(samples: list[Sample]) -> None:
    rng = np.random.default_rng(1)
    scene = make_scene(rng, scene_id="test-split")
    unknown = Sample(
        scene=scene, vectors=vectorize(scene), future_xy=np.zeros((0, 2), np.float32), variant=3
    )
    batch = collate([samples[1], unknown], CONFIG)
    assert batch.has_future.tolist() == [True, False]
    np.testing.assert_array_equal(batch.future_xy[0].numpy(), samples[1].future_xy)
    assert not batch.future_xy[1].any()
    assert batch.variant.tolist() == [0, 3]
    np.testing.assert_array_equal(batch.origin_city_xy[1].numpy(), scene.origin_city_xy)
    assert batch.rotation_rad[1].item() == scene.rotation_rad


def test_to_device_keeps_everything(samples: list[Sample]) -> None:
    batch = collate(samples, CONFIG)
    moved = batch.to("cpu")
    for f in dataclasses.fields(batch):
        a, b = getattr(batch, f.name), getattr(moved, f.name)
        if isinstance(a, torch.Tensor):
            assert torch.equal(a, b) and a.dtype == b.dtype
        else:
            assert a == b


def test_in_shared_memory_is_one_block_with_the_same_values(samples: list[Sample]) -> None:
    """What a DataLoader worker hands over: every tensor a view into one shared block."""
    batch = collate(samples, CONFIG)
    shared = batch.in_shared_memory()
    pointers = set()
    for f in dataclasses.fields(batch):
        a, b = getattr(batch, f.name), getattr(shared, f.name)
        if isinstance(a, torch.Tensor):
            assert torch.equal(a, b) and a.dtype == b.dtype and a.shape == b.shape, f.name
            assert b.is_shared() and b.is_contiguous(), f.name
            pointers.add(b.untyped_storage().data_ptr())
        else:
            assert a == b
    assert len(pointers) == 1
    assert torch.equal(shared.vectors, batch.vectors)


@pytest.mark.parametrize("split", [1, 3])
def test_edge_index_lists_every_frame_edge_with_its_scene_and_step(
    samples: list[Sample], split: int
) -> None:
    batch = collate(samples, dataclasses.replace(CONFIG, time_split_size=split))
    want = [
        (b, frame // split, int(i), int(j))
        for b, s in enumerate(samples)
        for frame in range(20)
        for i, j in zip(*s.scene.edges_at(frame), strict=True)
    ]
    assert batch.edge_index.dtype == torch.int64
    assert [tuple(e) for e in batch.edge_index.T.tolist()] == want
    assert batch.edge_nodes.dtype == torch.int16  # shipped: 4 bytes an edge
    assert batch.edge_counts.sum() == len(want)


def test_subset_equals_collating_the_chosen_scenes(samples: list[Sample]) -> None:
    batch = collate(samples, CONFIG)
    pick = [2, 0]
    sub = batch.subset(torch.tensor(pick))
    want = collate([samples[i] for i in pick], CONFIG)
    for f in dataclasses.fields(batch):
        a, b = getattr(sub, f.name), getattr(want, f.name)
        if isinstance(a, torch.Tensor):
            assert a.dtype == b.dtype and torch.equal(a, b), f.name
        else:
            assert a == b
    assert torch.equal(sub.adjacency, want.adjacency)
    assert torch.equal(sub.step_mask, want.step_mask)


def test_step_mask(samples: list[Sample]) -> None:
    batch = collate(samples, CONFIG)
    adj, mask, valid = batch.adjacency, batch.step_mask, batch.node_mask
    has_edge = adj.any(-1, keepdim=True)
    assert torch.equal(mask & has_edge, adj & has_edge)
    assert torch.equal(mask | has_edge, valid[:, None, None, :] | has_edge)
    assert mask.any(-1).all()  # every row, padding included, may attend somewhere


def test_rejects_mismatched_scenes(samples: list[Sample]) -> None:
    with pytest.raises(DataError, match="obs_steps"):
        collate(samples, dataclasses.replace(CONFIG, obs_steps=25))
    with pytest.raises(DataError, match="future_steps"):
        collate(samples, dataclasses.replace(CONFIG, future_steps=12))
    with pytest.raises(DataError, match="empty"):
        collate([], CONFIG)


@settings(max_examples=40, deadline=None)
@given(
    st.integers(0, 2**32 - 1),
    st.lists(st.tuples(st.integers(1, 6), st.integers(0, 8), st.integers(2, 4), st.booleans()),
             min_size=1, max_size=6),
    st.integers(1, 4),
    st.booleans(),
)  # fmt: skip
def test_batched_collate_is_collate_of_per_scene_vectors(
    seed: int, shapes: list[tuple[int, int, int, bool]], min_vectors: int, attributes: bool
) -> None:
    """Samples whose vectors collate makes for the whole batch (the stream's; augmented or not,
    any batch mix, any ``min_vectors``, lane attributes or not; a lane has >= 2 points: collate refuses one without a
    vector either way) collate to exactly the batch of the same samples with
    their vectors made and augmented one scene at a time."""
    rng = np.random.default_rng(seed)
    deferred, made = [], []
    for i, (a, n, m, augmented) in enumerate(shapes):
        scene = make_scene(rng, num_agents=a, num_lanes=n, min_lane_points=m,
                           max_lane_points=m + 4, scene_id=f"s{i}")  # fmt: skip
        vectors, future, params = vectorize(scene), scene.future_xy, None
        if augmented:
            params = AugmentParams(
                scale=float(rng.uniform(0.75, 1.25)),
                offsets=rng.normal(0, 0.2, (scene.num_nodes, 2)).astype(np.float32),
            )
            vectors, future = apply_augmentation(vectors, future, params, min_vectors)
        deferred.append(Sample(scene, None, future, augment=params, min_vectors=min_vectors))
        made.append(Sample(scene, vectors, future))
    config = dataclasses.replace(CONFIG, lane_attributes=attributes)
    got, want = collate(deferred, config), collate(made, config)
    for f in dataclasses.fields(want):
        a, b = getattr(got, f.name), getattr(want, f.name)
        if isinstance(b, torch.Tensor):
            assert a.dtype == b.dtype and torch.equal(a, b), f.name
        else:
            assert a == b, f.name
