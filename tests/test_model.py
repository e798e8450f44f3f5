"""FTGN model: parameter counts (FTGN_SPEC §6.1), canonical padding (§2.13), Table 1 rows,
gradients, temporal steps, probabilities, and reference checks of the fast code paths."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable
from typing import Any, cast

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from scene_factory import make_sample

from ftgn.errors import ConfigError
from ftgn.modeling.batch import Batch
from ftgn.modeling.collate import Sample, collate
from ftgn.modeling.model import FTGN, TABLE1_ROWS, ModelConfig, build_model, count_parameters
from ftgn.modeling.model.buckets import size_buckets
from ftgn.modeling.model.goals import GoalHead
from ftgn.modeling.model.layers import SelfAttn
from ftgn.modeling.model.temporal import NodeIndex
from ftgn.modeling.model.vectornet import SubGraph
from ftgn.pipeline.vectors import VECTOR_COLUMNS

FULL = ModelConfig()


def _samples(seed: int, sizes: list[tuple[int, int]]) -> list[Sample]:
    rng = np.random.default_rng(seed)
    return [
        make_sample(rng, num_agents=a, num_lanes=lanes, scene_id=f"s{seed}-{i}")
        for i, (a, lanes) in enumerate(sizes)
    ]


@pytest.fixture(scope="module")
def tiny() -> list[Sample]:
    return _samples(0, [(3, 4), (1, 2), (5, 6)])


def _model(config: ModelConfig, seed: int = 0) -> FTGN:
    torch.manual_seed(seed)
    return build_model(config)


# --- parameter counts ----------------------------------------------------------------------


@pytest.mark.parametrize(
    ("switches", "expected"),
    [
        ({}, 1_859_587),
        ({"key_bias": False}, 1_858_947),
        ({"seq_memory": False, "scene_memory": False}, 1_761_283),
        ({"seq_memory": False}, 1_810_435),
        ({"scene_memory": False}, 1_810_435),
        ({"endpoint_source": "agent"}, 1_844_355),
        ({"endpoint_source": "context"}, 1_808_515),
    ],
    ids=["full", "no-key-bias", "tg-only", "tg+scene", "tg+seq", "agent", "context"],
)
def test_parameter_count(switches: dict[str, Any], expected: int) -> None:
    assert count_parameters(build_model(dataclasses.replace(FULL, **switches))) == expected


def test_module_parameter_counts() -> None:
    m = build_model(FULL)
    t, c, h = m.temporal, m.context, cast(GoalHead, m.head)  # FULL has the goal head
    counts: dict[str, tuple[torch.nn.Module | list[torch.nn.Module], int]] = {
        "subgraph": (m.vectornet.subgraph, 25_152),
        "global graph": (m.vectornet.global_graph, 49_536),
        "temporal attention": (t.attn, 49_536),
        "sequential GRU": (t.seq_gru, 99_072),
        "agent enhancer": ([c.scene_attn, c.lane_attn], 99_072),
        "fuser": (c.fuser, 230_272),
        "map decoder": (c.map_decoder, 82_432),
        "Phi_mem": (m.memory, 166_144),
        "scene GRU": (t.scene_gru, 99_072),
        "time fuser + encoding": ([t.time_fuser, t.time_encode], 49_920),
        "goal heads": (h, 909_379),
        "agent proposer": (cast(torch.nn.Module, h.agent_proposer), 52_614),  # both sources
        "map proposer": (cast(torch.nn.Module, h.map_proposer), 18_310),
        "point subgraph": ([h.point_feature.agent_decoder, h.point_feature.point_layers], 272_512),
        "goal cross-attn": (h.point_feature.goal_attn, 49_536),
        "endpoint decoder": (h.point_feature.decoder, 378_112),
        "scorer": (h.scorer, 17_283),
        "refiner": (h.refiner, 17_542),
        "trajectory": (h.completion, 103_470),
    }
    for name, (mods, want) in counts.items():
        mods = mods if isinstance(mods, list) else [mods]
        assert sum(count_parameters(x) for x in mods) == want, name


def test_table1_presets() -> None:
    switches = ["tg", "seq_memory", "scene_memory", "goal_pred", "goal_loss"]
    table = {
        1: (0, 0, 0, 0, 0), 2: (1, 0, 0, 0, 0), 3: (1, 1, 0, 0, 0), 4: (1, 0, 1, 0, 0),
        5: (1, 1, 1, 0, 0), 6: (1, 1, 1, 1, 0), 7: (1, 1, 1, 1, 1),
    }  # fmt: skip
    for row, flags in table.items():
        cfg = ModelConfig.table1_row(row)
        assert tuple(int(getattr(cfg, s)) for s in switches) == flags
        assert cfg.fuse_time and cfg.time_split_size == 2
    assert ModelConfig.table1_row(7) == FULL
    with pytest.raises(ConfigError):
        ModelConfig.table1_row(8)
    with pytest.raises(ConfigError):
        ModelConfig(tg=False)  # memories need the temporal graph
    with pytest.raises(ConfigError):
        ModelConfig(endpoint_source="map")  # type: ignore[arg-type]
    assert not any(c.tg_residual for c in TABLE1_ROWS.values())  # presets = the official loop


# --- canonical padding ---------------------------------------------------------------------


@pytest.mark.parametrize(("row", "residual"), [(1, False), (5, False), (7, False), (7, True)])
def test_scene_alone_equals_scene_in_padded_batch(row: int, residual: bool) -> None:
    config = dataclasses.replace(  # one padded batch
        ModelConfig.table1_row(row), size_buckets=1, tg_residual=residual
    )
    small = _samples(1, [(2, 3)])[0]
    big = _samples(2, [(6, 12), (4, 9)])
    model = _model(config).eval()
    with torch.no_grad():
        alone = model(collate([small], config))
        mixed = model(collate([big[0], small, big[1]], config))
        last = model(collate([*big, small], config))
    for other, i in ((mixed, 1), (last, 2)):
        for name in ("trajectories", "logits", "probabilities", "goals"):
            ref = getattr(alone, name)[0]
            # 1e-5 of the output's scale: float32 rounding is relative, and an untrained
            # residual loop (tg_residual) outputs tens of metres
            atol = 1e-5 * max(1.0, float(ref.abs().max()))
            torch.testing.assert_close(getattr(other, name)[i], ref, atol=atol, rtol=1e-5)


def test_size_buckets_change_nothing() -> None:
    samples = _samples(4, [(2, 2)] * 6 + [(8, 60)] + [(3, 3)] * 2)
    config = dataclasses.replace(FULL, size_buckets=4)
    batch = collate(samples, config)
    groups = size_buckets(batch.num_nodes, config.size_buckets, config.hidden)
    assert len(groups) > 1
    assert sorted(torch.cat(groups).tolist()) == list(range(len(samples)))
    model = _model(config)
    plain = _model(dataclasses.replace(config, size_buckets=1))
    split, whole = model(batch), plain(batch)
    for name in ("trajectories", "logits", "probabilities", "goals", "proposals"):
        torch.testing.assert_close(getattr(split, name), getattr(whole, name), atol=1e-5, rtol=1e-5)
    loss_split = model.loss(batch, split)["total"]
    torch.testing.assert_close(loss_split, plain.loss(batch, whole)["total"])
    loss_split.backward()  # type: ignore[no-untyped-call]  # untyped in torch's stubs
    assert all(p.grad is not None for n, p in model.named_parameters() if "key.bias" not in n)


def _saved_bytes(model: FTGN, batch: Batch) -> tuple[torch.Tensor, int]:
    """The loss of ``model`` on ``batch`` and the bytes of the distinct storages autograd holds
    for its backward."""
    storages: dict[int, int] = {}

    def pack(t: torch.Tensor) -> torch.Tensor:
        s = t.untyped_storage()
        storages[s.data_ptr()] = s.nbytes()
        return t

    with torch.autograd.graph.saved_tensors_hooks(pack, lambda t: t):
        loss = model.loss(batch, model(batch))["total"]
    return loss, sum(storages.values())


def test_recompute_memory_gives_the_same_gradients_for_less_memory() -> None:
    batch = collate(_samples(5, [(4, 9), (2, 3), (6, 12)]), FULL)
    held, recomputed = _model(FULL), _model(FULL).recompute_memory()
    loss_held, bytes_held = _saved_bytes(held, batch)
    loss_recomputed, bytes_recomputed = _saved_bytes(recomputed, batch)
    assert bytes_recomputed < 0.8 * bytes_held
    assert torch.equal(loss_held, loss_recomputed)
    loss_held.backward()  # type: ignore[no-untyped-call]  # untyped in torch's stubs
    loss_recomputed.backward()  # type: ignore[no-untyped-call]  # untyped in torch's stubs
    grads = dict(recomputed.named_parameters())
    for name, p in held.named_parameters():
        if p.grad is None:
            assert grads[name].grad is None, name
        else:
            assert torch.equal(p.grad, cast(torch.Tensor, grads[name].grad)), name
    with torch.no_grad():  # inference: nothing to hold, nothing recomputed
        out = recomputed(batch)
    torch.testing.assert_close(out.trajectories, held(batch).trajectories, atol=0, rtol=0)


def test_size_buckets_isolate_a_large_scene() -> None:
    n = torch.tensor([100] * 63 + [600])
    groups = size_buckets(n, 4, 128)
    assert [len(g) for g in groups] == [63, 1] and groups[1].tolist() == [63]
    assert len(size_buckets(n, 1, 128)) == 1
    assert size_buckets(torch.tensor([7]), 4, 128)[0].tolist() == [0]


# --- every Table 1 row trains --------------------------------------------------------------


def _unused(config: ModelConfig, name: str) -> bool:
    """Parameters that a config builds but never uses (they get no gradient)."""
    self_attention = ("vectornet.global_graph", "temporal.attn", "memory.")
    if name.endswith("key.bias") and name.startswith(self_attention):
        return True  # held for the spec's layout, never used (FTGN_SPEC §2.0)
    if name.startswith("temporal.") and not config.tg:
        return True
    if name.startswith(("temporal.time_fuser", "temporal.time_encode")) and not config.fuse_time:
        return True
    if name.startswith("temporal.seq_gru") and not config.seq_memory:
        return True
    if name.startswith("temporal.scene_gru") and not config.scene_memory:
        return True
    if name.startswith("memory.") and not (config.goal_pred or config.scene_memory):
        return True
    return name.startswith("context.map_decoder") and not config.goal_pred


@pytest.mark.parametrize("row", sorted(TABLE1_ROWS))
def test_table1_row_trains(row: int, tiny: list[Sample]) -> None:
    config = ModelConfig.table1_row(row)
    model = _model(config)
    batch = collate(tiny, config)
    out = model(batch)
    assert out.trajectories.shape == (3, 6, 30, 2)
    assert out.logits.shape == out.probabilities.shape == (3, 6)
    assert out.goals.shape == (3, 6, 2)
    assert (out.proposals is not None) == config.goal_pred
    terms = model.loss(batch, out)
    assert set(terms) == {"traj", "goal", "score", "total"}
    assert all(torch.isfinite(v) for v in terms.values())
    terms["total"].backward()  # type: ignore[no-untyped-call]  # untyped in torch's stubs
    used = {name for name, _ in model.named_parameters() if not _unused(config, name)}
    for name, p in model.named_parameters():
        if name in used:
            assert p.grad is not None, f"no gradient reaches {name} in row {row}"
            assert torch.isfinite(p.grad).all(), name
        else:
            assert p.grad is None, f"{name} should be unused in row {row}"
    # The loss trains only the best mode; every mode's outputs reach every used parameter.
    model.zero_grad()
    out = model(batch)
    (out.trajectories.square().mean() + out.logits.square().mean()).backward()
    for name, p in model.named_parameters():
        if name in used:
            assert p.grad is not None and p.grad.abs().sum() > 0, name


@pytest.mark.parametrize("split", [1, 2, 3, 7])
def test_temporal_loop_runs_ceil_steps(split: int, tiny: list[Sample]) -> None:
    config = dataclasses.replace(FULL, time_split_size=split)
    model = _model(config)
    calls = {"attn": 0, "scene": 0, "seq": 0}
    model.temporal.attn.register_forward_hook(
        lambda *_: calls.__setitem__("attn", calls["attn"] + 1)
    )
    model.temporal.scene_gru.register_forward_hook(
        lambda *_: calls.__setitem__("scene", calls["scene"] + 1)
    )
    model.temporal.seq_gru.register_forward_hook(
        lambda *_: calls.__setitem__("seq", calls["seq"] + 1)
    )
    with torch.no_grad():
        model(collate(tiny, config))
    assert calls == dict.fromkeys(calls, math.ceil(20 / split))


def test_probabilities(tiny: list[Sample]) -> None:
    model = _model(FULL)
    batch = collate(tiny, FULL)
    with torch.no_grad():
        train = model(batch)
        model.eval()
        val = model(batch)
    torch.testing.assert_close(val.probabilities.sum(-1), torch.ones(3))
    torch.testing.assert_close(val.probabilities, (val.logits / 0.3).softmax(-1))
    torch.testing.assert_close(train.probabilities, train.logits.softmax(-1))
    torch.testing.assert_close(val.trajectories, train.trajectories)  # no dropout, no batch norm


def test_goal_is_the_last_trajectory_point(tiny: list[Sample]) -> None:
    with torch.no_grad():
        out = _model(FULL)(collate(tiny, FULL))
    assert torch.equal(out.trajectories[:, :, -1], out.goals)


def test_city_trajectories_invert_the_normalization(tiny: list[Sample]) -> None:
    batch = collate(tiny, FULL)
    with torch.no_grad():
        out = _model(FULL)(batch)
    city = out.city_trajectories(batch)
    assert city.dtype == np.float64
    for b, s in enumerate(tiny):
        np.testing.assert_allclose(city[b], s.scene.to_city(out.trajectories[b].numpy()), atol=1e-9)


# --- the fast paths equal the plain formulas -----------------------------------------------


def _reference_subgraph(sub: SubGraph, vectors: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """FTGN_SPEC §2.1 literally: 128-wide input, 19 slots, n_j = max over valid k != j."""
    p, v, _ = vectors.shape
    wide = vectors.new_zeros(p, v, 128)
    wide[..., list(VECTOR_COLUMNS)] = vectors
    h = wide
    others = valid[:, None, :] & ~torch.eye(v, dtype=torch.bool)[None]  # (P, j, k)
    for layer in sub.layers:
        e = layer(h)  # (P, V, D)
        cand = e[:, None, :, :].expand(p, v, v, e.shape[-1])
        n = cand.masked_fill(~others[..., None], float("-inf")).amax(dim=2).clamp(min=0)
        h = torch.cat([e, n], dim=-1)
    return h.amax(dim=1)


def test_subgraph_matches_reference() -> None:
    torch.manual_seed(0)
    sub = SubGraph(128)
    counts = torch.tensor([1, 2, 9, 9, 10, 19, 3, 18, 1])
    valid = torch.arange(19) < counts[:, None]
    vectors = torch.randn(len(counts), 19, len(VECTOR_COLUMNS)) * valid[..., None]
    fast = sub(vectors, valid)
    ref = _reference_subgraph(sub, vectors, valid)
    torch.testing.assert_close(fast, ref, atol=1e-5, rtol=1e-5)
    g_fast = torch.autograd.grad(fast.square().sum(), list(sub.parameters()))
    g_ref = torch.autograd.grad(ref.square().sum(), list(sub.parameters()))
    for a, b in zip(g_fast, g_ref, strict=True):
        torch.testing.assert_close(a, b, atol=1e-4, rtol=1e-4)


def test_time_fusion_touches_agent_rows_only(tiny: list[Sample]) -> None:
    model = _model(FULL)
    batch = collate(tiny, FULL)
    x = torch.randn(3, batch.max_nodes, 128)
    t = torch.rand(3)
    index = FTGN.node_index(batch)
    fast = model.temporal._fuse_time(x, t, index)
    g1, phi = model.temporal.time_fuser, model.temporal.time_encode
    ref = x + g1((x + phi(t)[:, None]) * batch.agent_mask[..., None])
    torch.testing.assert_close(fast, ref)


@pytest.mark.parametrize("residual", [False, True])
def test_tg_residual_keeps_the_input(residual: bool, tiny: list[Sample]) -> None:
    """With the temporal attention's values zeroed (and no time fusion), the official loop
    zeroes every node while ``tg_residual`` passes X^VN through (layer-normalized)."""
    config = dataclasses.replace(FULL, tg_residual=residual, fuse_time=False)
    model = _model(config)
    for head in cast(Iterable[SelfAttn], model.temporal.attn.heads):
        torch.nn.init.zeros_(head.value.weight)
        torch.nn.init.zeros_(head.value.bias)
    batch = collate(tiny, config)
    x = torch.randn(3, batch.max_nodes, 128)
    with torch.no_grad():
        state = model.temporal(
            x, batch.step_mask, batch.step_time_s, FTGN.node_index(batch), model.memory, False
        )
    expected = F.layer_norm(x, (128,)) if residual else torch.zeros_like(x)
    torch.testing.assert_close(state.x, expected, atol=1e-5, rtol=1e-5)


def test_dual_attention_is_two_independent_heads() -> None:
    torch.manual_seed(0)
    model = build_model(FULL)
    attn = model.temporal.attn
    x = torch.randn(2, 7, 128)
    mask = torch.rand(2, 1, 7, 7) > 0.5
    mask[..., 0] = True
    parts = []
    for head in cast(Iterable[SelfAttn], attn.heads):
        q, k, v = head.query(x), F.linear(x, head.key.weight), head.value(x)
        s = (q / 8.0) @ k.transpose(-1, -2) - 10000.0 * (~mask[:, 0]).float()
        parts.append(s.softmax(-1) @ v)
    torch.testing.assert_close(attn(x, mask), torch.cat(parts, -1), atol=1e-5, rtol=1e-5)


def test_node_index(tiny: list[Sample]) -> None:
    batch: Batch = collate(tiny, FULL)
    index: NodeIndex = FTGN.node_index(batch)
    n = batch.max_nodes
    rows = [b * n + k for b, s in enumerate(tiny) for k in range(s.scene.num_agents)]
    assert index.agent_rows.tolist() == rows
    assert index.agent_scene.tolist() == [r // n for r in rows]


def test_scene_without_lanes_stays_finite() -> None:
    samples = _samples(5, [(1, 0), (2, 0), (3, 2)])
    model = _model(FULL)
    batch = collate(samples, FULL)
    out = model(batch)
    terms = model.loss(batch, out)
    terms["total"].backward()  # type: ignore[no-untyped-call]  # untyped in torch's stubs
    assert torch.isfinite(out.trajectories).all() and torch.isfinite(terms["total"])
    assert all(torch.isfinite(p.grad).all() for p in model.parameters() if p.grad is not None)
