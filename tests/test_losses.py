"""Loss terms of FTGN_SPEC §3.1 on hand-made outputs."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from scene_factory import make_sample

from ftgn.errors import DataError
from ftgn.modeling.batch import Batch
from ftgn.modeling.collate import Sample, collate
from ftgn.modeling.model import ModelConfig, ModelOutput
from ftgn.modeling.model.losses import best_mode, ftgn_loss
from ftgn.modeling.model.output import score_logits

K, T = 6, 30


@pytest.fixture(scope="module")
def batch() -> Batch:
    rng = np.random.default_rng(3)
    return collate([make_sample(rng, scene_id=f"s{i}") for i in range(3)], ModelConfig())


def _output(batch: Batch, seed: int = 0) -> ModelOutput:
    g = torch.Generator().manual_seed(seed)
    traj = batch.future_xy[:, None] + torch.randn(3, K, T, 2, generator=g) * 2
    logits = torch.randn(3, K, generator=g)
    return ModelOutput(traj, logits, logits.softmax(-1), traj[:, :, -1], None)


def test_best_mode_is_the_closest_goal_first_on_ties() -> None:
    goals = torch.tensor([[[3.0, 0.0], [1.0, 0.0], [-1.0, 0.0], [5.0, 5.0]]])
    future = torch.zeros(1, T, 2)
    assert best_mode(goals, future).tolist() == [1]  # |1| == |-1|: the first one wins
    future[:, -1] = torch.tensor([4.0, 4.0])
    assert best_mode(goals, future).tolist() == [3]


def test_terms_match_their_definitions(batch: Batch) -> None:
    out = _output(batch)
    config = ModelConfig()
    terms = ftgn_loss(out, batch, config)
    k = best_mode(out.goals, batch.future_xy)
    rows = torch.arange(3)
    diff = out.trajectories[rows, k] - batch.future_xy
    huber = torch.where(diff.abs() < 1, 0.5 * diff**2, diff.abs() - 0.5)
    torch.testing.assert_close(terms["traj"], huber.mean())
    gdiff = out.goals[rows, k] - batch.future_xy[:, -1]
    torch.testing.assert_close(
        terms["goal"], torch.where(gdiff.abs() < 1, 0.5 * gdiff**2, gdiff.abs() - 0.5).mean()
    )
    logp = out.logits.log_softmax(-1)
    torch.testing.assert_close(terms["score"], -logp[rows, k].mean())
    torch.testing.assert_close(terms["total"], terms["traj"] + terms["goal"] + terms["score"])


def test_switches(batch: Batch) -> None:
    out = _output(batch, seed=1)
    no_goal = ModelConfig(goal_loss=False)
    assert ftgn_loss(out, batch, no_goal)["goal"].item() == 0.0
    k = best_mode(out.goals, batch.future_xy)
    hot = ModelConfig(temperature_validation=False)
    torch.testing.assert_close(
        ftgn_loss(out, batch, hot)["score"], F.cross_entropy(out.logits / 0.3, k)
    )
    assert torch.equal(score_logits(out.logits, ModelConfig(), training=True), out.logits)
    torch.testing.assert_close(
        score_logits(out.logits, ModelConfig(), training=False), out.logits / 0.3
    )


def test_gradient_reaches_only_the_best_trajectory(batch: Batch) -> None:
    out = _output(batch, seed=2)
    traj = out.trajectories.clone().requires_grad_(True)
    out = dataclasses.replace(out, trajectories=traj, goals=traj[:, :, -1])
    # Tensor.backward is untyped in torch's stubs.
    ftgn_loss(out, batch, ModelConfig())["total"].backward()  # type: ignore[no-untyped-call]
    k = best_mode(out.goals, batch.future_xy)
    assert traj.grad is not None
    touched = traj.grad.abs().sum(dim=(2, 3)) > 0
    assert touched.tolist() == [[j == int(k[b]) for j in range(K)] for b in range(3)]


def test_needs_a_future(batch: Batch) -> None:
    rng = np.random.default_rng(0)
    s = make_sample(rng)
    blind = collate([Sample(s.scene, s.vectorized(), np.zeros((0, 2), np.float32))], ModelConfig())
    out = _output(batch)
    out = ModelOutput(out.trajectories[:1], out.logits[:1], out.probabilities[:1],
                      out.goals[:1], None)  # fmt: skip
    with pytest.raises(DataError, match="future"):
        ftgn_loss(out, blind, ModelConfig())
