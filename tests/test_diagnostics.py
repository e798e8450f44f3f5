"""Node spread of the temporal graph (modeling/diagnostics.py): the measure on known inputs and
the official loop's collapse against the residual loop on an untrained model."""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable
from typing import cast

import numpy as np
import pytest
import torch
from scene_factory import make_sample

from ftgn.errors import ConfigError
from ftgn.modeling.collate import collate
from ftgn.modeling.diagnostics import node_spread, spread
from ftgn.modeling.model import ModelConfig, build_model
from ftgn.modeling.model.layers import SelfAttn


def test_spread_of_known_scenes() -> None:
    a = torch.tensor([3.0, 4.0])
    x = torch.stack([
        torch.stack([a, a, torch.tensor([99.0, 99.0])]),  # two equal nodes + padding: 0
        torch.stack([a, -a, torch.zeros(2)]),  # opposite nodes: mean 0, spread 1
    ])  # fmt: skip
    mask = torch.tensor([[True, True, False], [True, True, False]])
    norm, value = spread(x, mask)
    assert norm == pytest.approx(5.0)
    assert value == pytest.approx(0.5)  # mean of 0 and 1
    one = torch.tensor([[True, False, False], [True, True, False]])
    assert spread(x, one)[1] == pytest.approx(1.0)  # single-node scenes are left out
    with pytest.raises(ConfigError):
        spread(x, torch.tensor([[True, False, False], [True, False, False]]))


def test_node_spread_rows_and_zeroed_attention() -> None:
    rng = np.random.default_rng(0)
    samples = [
        make_sample(rng, num_agents=a, num_lanes=n, scene_id=f"d{a}") for a, n in ((2, 5), (4, 3))
    ]
    for residual in (False, True):
        config = ModelConfig(hidden=32, tg_residual=residual, fuse_time=False)
        torch.manual_seed(0)
        model = build_model(config)
        for head in cast(Iterable[SelfAttn], model.temporal.attn.heads):  # every output is 0
            torch.nn.init.zeros_(head.value.weight)
            torch.nn.init.zeros_(head.value.bias)
        batch = collate(samples, config)
        rows = node_spread(model, batch)
        assert [r.step for r in rows] == ["X^VN"] + [f"s={s}" for s in range(1, 11)]
        if residual:  # every step is LN(X^VN): the nodes stay as distinct as they were
            g, _ = model.static_features(batch)
            expected = spread(torch.nn.functional.layer_norm(g, (32,)), batch.node_mask)[1]
            assert expected > 0
            assert [r.spread for r in rows[1:]] == pytest.approx([expected] * 10, rel=1e-4)
        else:  # the official loop replaces every node by the (zero) attention output
            assert all(r.spread == 0.0 and r.norm == 0.0 for r in rows[1:])
    with pytest.raises(ConfigError, match="tg"):
        no_tg = dataclasses.replace(ModelConfig.table1_row(1), hidden=32)
        node_spread(build_model(no_tg), collate(samples, no_tg))
