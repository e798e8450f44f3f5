"""Constant-velocity baseline: exact on straight constant-speed lines, still when standing."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from ftgn.modeling.baselines import (
    constant_velocity,
    constant_velocity_batch,
    constant_velocity_for_scene,
    replicate_k,
)
from ftgn.modeling.metrics import forecasting_metrics
from ftgn.pipeline.records import SceneRecord, default_track_labels


def _line(t_s: np.ndarray, p0: tuple[float, float], v: tuple[float, float]) -> np.ndarray:
    line: np.ndarray = np.asarray(p0) + t_s[:, None] * np.asarray(v)
    return line


@pytest.mark.parametrize(
    ("p0", "v", "window"),
    [((0.0, 0.0), (3.0, 4.0), 10), ((100.0, -50.0), (-7.5, 0.25), 3), ((1.0, 2.0), (0, 12), 19)],
    ids=["diagonal", "slow-y-short-window", "full-window"],
)
def test_straight_line_at_constant_speed_is_exact(
    p0: tuple[float, float], v: tuple[float, float], window: int
) -> None:
    t_obs = np.arange(20) * 0.1
    t_fut = 1.9 + np.arange(1, 31) * 0.1
    got = constant_velocity(_line(t_obs, p0, v), 30, 0.1, window)
    np.testing.assert_allclose(got, _line(t_fut, p0, v), rtol=0, atol=1e-9)
    assert got.dtype == np.float64 and got.shape == (30, 2)


def test_observation_times_remove_timestamp_jitter() -> None:
    rng = np.random.default_rng(0)
    t_obs = np.arange(20) * 0.1 + rng.uniform(-0.004, 0.004, 20)
    xy = _line(t_obs, (5.0, 5.0), (2.0, -1.0))
    got = constant_velocity(xy, 30, 0.1, 10, obs_time_s=t_obs)
    np.testing.assert_allclose(got, _line(t_obs[-1] + np.arange(1, 31) * 0.1, (5, 5), (2, -1)))


@pytest.mark.parametrize("n_obs", [1, 2, 20], ids=["single-point", "two-points", "full"])
def test_standing_still_stays_put(n_obs: int) -> None:
    xy = np.tile([[12.5, -3.0]], (n_obs, 1))
    got = constant_velocity(xy, 30)
    np.testing.assert_array_equal(got, np.tile([[12.5, -3.0]], (30, 1)))


def test_window_uses_only_the_last_steps() -> None:
    # Stopped for 15 steps, then moving at 1 m/step for the last 5: window 5 sees only the motion.
    x = np.r_[np.zeros(15), np.arange(1, 6)]
    xy = np.stack([x, np.zeros(20)], axis=1)
    got = constant_velocity(xy, 3, dt_s=0.1, window=5)
    np.testing.assert_allclose(got[:, 0], [6.0, 7.0, 8.0])
    assert constant_velocity(xy, 1, window=10)[0, 0] == pytest.approx(5.5)  # mean over 1 s


def test_batched_equals_single() -> None:
    rng = np.random.default_rng(1)
    xy = np.cumsum(rng.normal(size=(5, 20, 2)), axis=1)
    t = np.arange(20) * 0.1 + rng.uniform(-0.003, 0.003, (5, 20))
    batched = constant_velocity_batch(xy, 30, 0.1, 10, obs_time_s=t)
    single = np.stack([constant_velocity(xy[i], 30, 0.1, 10, obs_time_s=t[i]) for i in range(5)])
    np.testing.assert_allclose(batched, single, rtol=0, atol=1e-12)
    np.testing.assert_allclose(
        constant_velocity_batch(xy, 30), np.stack([constant_velocity(x, 30) for x in xy]), atol=0
    )


def test_replicate_k_is_uniform_and_scores_like_k1() -> None:
    traj = _line(np.arange(30) * 0.1, (0, 0), (1, 0))
    trajs, probs = replicate_k(traj, 6)
    assert trajs.shape == (6, 30, 2) and np.all(trajs == traj)
    np.testing.assert_allclose(probs, np.full(6, 1 / 6))
    gt = traj + np.array([0.0, 3.0])
    k6 = forecasting_metrics({0: trajs}, {0: gt}, {0: probs})
    k1 = forecasting_metrics({0: traj[None]}, {0: gt}, None)
    for key in ("minADE", "minFDE", "MR"):
        assert k6[key] == k1[key]
    assert k6["brier-minFDE"] == pytest.approx((5 / 6) ** 2 + 3.0)


def test_for_scene_uses_agent_track_and_times() -> None:
    t_obs = (np.arange(20) * 0.1).astype(np.float32)
    agent = _line(t_obs.astype(np.float64), (0.0, -4.0), (0.0, 10.0)).astype(np.float32)
    other = np.zeros((3, 2), np.float32)
    rec = SceneRecord(
        scene_id="1",
        split="val",
        city="PIT",
        origin_city_xy=np.zeros(2),
        rotation_rad=0.0,
        start_timestamp_s=0.0,
        obs_time_s=t_obs,
        agent_kind=np.array([0, 1], np.int8),
        agent_object_type=default_track_labels(np.array([0, 1]))[0],
        agent_category=default_track_labels(np.array([0, 1]))[1],
        agent_track_id=("a", "b"),
        agent_offsets=np.array([0, 20, 23], np.int32),
        agent_xy=np.concatenate([agent, other]),
        agent_frame=np.r_[np.arange(20), [17, 18, 19]].astype(np.uint8),
        lane_id=np.zeros(0, np.int64),
        lane_offsets=np.zeros(1, np.int32),
        lane_xy=np.zeros((0, 2), np.float32),
        lane_turn=np.zeros(0, np.int8),
        lane_intersection=np.zeros(0, np.int8),
        lane_traffic_control=np.zeros(0, np.int8),
        future_xy=np.zeros((30, 2), np.float32),
        edge_offsets=np.zeros(21, np.int32),
        edge_src=np.zeros(0, np.int16),
        edge_dst=np.zeros(0, np.int16),
    )
    trajs, probs = constant_velocity_for_scene(rec, k=6)
    assert trajs.shape == (6, 30, 2) and probs.shape == (6,)
    want = np.stack([np.zeros(30), 15.0 + np.arange(1, 31)], axis=1)  # 10 m/s along +y
    np.testing.assert_allclose(trajs[0], want, atol=1e-4)


@pytest.mark.parametrize(
    ("args", "kwargs"),
    [
        ((np.zeros((0, 2)), 30), {}),
        ((np.zeros((5, 3)), 30), {}),
        ((np.zeros((5, 2)), 30), {"window": 0}),
    ],
    ids=["no-points", "bad-width", "zero-window"],
)
def test_rejects_bad_input(args: tuple[Any, ...], kwargs: dict[str, Any]) -> None:
    with pytest.raises(ValueError):
        constant_velocity(*args, **kwargs)
