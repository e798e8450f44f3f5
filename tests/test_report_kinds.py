"""The report's slice and failure definitions on constructed trajectories (scene frame: the AGENT
at the origin heading +y, 10 Hz): every maneuver, speed change, defect, lane change and failure
kind, and the slice means."""

from __future__ import annotations

import numpy as np
import pytest

from ftgn.modeling.metrics import MetricAccumulator
from ftgn.modeling.report import motion
from ftgn.modeling.report.failures import (
    DEFECT,
    FAILURE_KINDS,
    HIT,
    HIT_LABEL,
    INACCURATE,
    LANE_CHANGE,
    MODE_MISSING,
    failure_codes,
    failure_counts,
    worst,
)
from ftgn.modeling.report.slices import bin_codes, bin_labels, difference, mean_metrics, row
from ftgn.pipeline.cache.index.columns import STOP_SPEED_MPS, TURN_THRESHOLD_DEG

DT = 0.1
OBS, FUT = 20, 30


def observed(speed: float = 10.0) -> np.ndarray:
    """(20, 2) straight history along +y ending at the origin."""
    t = np.arange(-OBS + 1, 1) * DT
    return np.stack([np.zeros(OBS), speed * t], axis=1)


def arc(turn_deg: float, speed: float = 10.0) -> np.ndarray:
    """(30, 2) future at constant speed whose heading turns by ``turn_deg`` (left positive),
    uniformly over the first 2 s, then goes straight."""
    n1 = 20
    rate = np.radians(turn_deg) / n1
    heading = np.pi / 2 + np.concatenate(
        [rate * np.arange(1, n1 + 1), np.full(FUT - n1, rate * n1)]
    )
    steps = speed * DT * np.stack([np.cos(heading), np.sin(heading)], axis=1)
    return np.cumsum(steps, axis=0)


def braking_to_rest(speed: float = 10.0) -> np.ndarray:
    """(30, 2) future along +y decelerating uniformly to rest in 2 s, then standing."""
    t = np.arange(1, FUT + 1) * DT
    t_stop = 2.0
    a = speed / t_stop
    tt = np.minimum(t, t_stop)
    return np.stack([np.zeros(FUT), speed * tt - a * tt * tt / 2], axis=1)


def one(future: np.ndarray, obs: np.ndarray | None = None) -> int:
    obs = observed() if obs is None else obs
    return int(motion.maneuvers(obs[None], future[None], DT)[0])


@pytest.mark.parametrize(
    ("future", "want"),
    [
        (arc(0.0), motion.STRAIGHT),
        (arc(TURN_THRESHOLD_DEG - 5), motion.STRAIGHT),
        (arc(90.0), motion.LEFT),
        (arc(-90.0), motion.RIGHT),
        (arc(175.0, speed=5.0), motion.UTURN),
        (arc(-160.0, speed=5.0), motion.UTURN),
        (braking_to_rest(), motion.STOP),
    ],
    ids=["straight", "slight bend", "left", "right", "U-turn left", "U-turn right", "stop"],
)
def test_maneuver_of_constructed_futures(future: np.ndarray, want: int) -> None:
    assert one(future) == want


def test_moving_off_from_rest_has_no_heading_to_compare() -> None:
    standing = np.zeros((OBS, 2))
    assert one(arc(0.0), standing) == motion.UNDEFINED
    assert one(np.zeros((FUT, 2)), standing) == motion.STOP  # stays at rest: a stop


def test_predictions_are_classified_like_the_ground_truth() -> None:
    preds = np.stack([arc(0.0), arc(90.0), arc(-90.0), braking_to_rest()])[None]
    codes = motion.maneuvers(observed()[None], preds, DT)
    assert codes.shape == (1, 4)
    assert codes[0].tolist() == [motion.STRAIGHT, motion.LEFT, motion.RIGHT, motion.STOP]


def test_speed_change() -> None:
    t = np.arange(1, FUT + 1) * DT
    fast = np.stack([np.zeros(FUT), 10 * t + 2.0 * t * t], axis=1)  # +2 m/s² -> +12 m/s
    slow = np.stack([np.zeros(FUT), 10 * t - 1.0 * t * t], axis=1)  # -1 m/s² -> -6 m/s
    steady = np.stack([np.zeros(FUT), 10 * t + 0.2 * t * t], axis=1)  # +1.2 m/s
    obs = np.repeat(observed()[None], 4, axis=0)
    fut = np.stack([fast, slow, steady, braking_to_rest()])
    codes = motion.speed_change_codes(obs, fut, DT)
    labels = [motion.SPEED_CHANGES[c] for c in codes]
    assert labels == ["accelerating", "braking", "steady", "braking"]


def test_data_defects() -> None:
    last = np.zeros((4, 2))
    t = np.arange(1, FUT + 1) * DT
    normal = arc(90.0)
    hard_but_real = braking_to_rest(speed=15.0)  # 7.5 m/s²: a hard stop, not a defect
    too_fast = np.stack([np.zeros(FUT), (motion.MAX_SPEED_MPS + 5) * t], axis=1)
    jump = np.stack([np.zeros(FUT), 10 * t], axis=1)
    jump[15:, 0] += 6.0  # the track teleports 6 m sideways in one step
    fut = np.stack([normal, hard_but_real, too_fast, jump])
    assert motion.data_defects(last, fut, DT).tolist() == [False, False, True, True]
    vmax, amax = motion.kinematics(last, fut, DT)
    assert vmax[2] == pytest.approx(motion.MAX_SPEED_MPS + 5)
    assert amax[1] == pytest.approx(7.5, rel=0.05)


def lanes(*lines: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    xy = np.concatenate(lines)
    off = np.concatenate([[0], np.cumsum([len(line) for line in lines])]).astype(np.int32)
    return xy, off


def straight_lane(x: float, y0: float = -40.0, y1: float = 80.0, n: int = 25) -> np.ndarray:
    return np.stack([np.full(n, x), np.linspace(y0, y1, n)], axis=1)


def test_lane_change_across_two_parallel_lanes() -> None:
    width = 3.5
    xy, off = lanes(straight_lane(0.0), straight_lane(width), straight_lane(-width, 80, -40))
    t = np.arange(1, FUT + 1) * DT
    keep = np.stack([np.zeros(FUT), 10 * t], axis=1)
    # A smooth shift into the right-hand neighbour lane over 2 s.
    shift = np.clip((t - 0.5) / 2.0, 0, 1)
    change = np.stack([width * (3 * shift**2 - 2 * shift**3), 10 * t], axis=1)
    last = np.zeros((2, 2))
    got = motion.lane_changes(last, np.stack([keep, change]), [xy, xy], [off, off])
    assert got.tolist() == [False, True]
    drift = motion.lane_drift_m(np.concatenate([[[0, 0]], change]), xy, off)
    assert drift == pytest.approx(-width, abs=0.3)  # to the right: negative


def test_following_a_curved_lane_is_no_lane_change() -> None:
    # A lane that bends 90° to the left with a 20 m radius, and a path along it 0.8 m off centre.
    a = np.linspace(0, np.pi / 2, 40)
    bend = np.stack([20 * np.cos(a) - 20, 20 * np.sin(a)], axis=1)
    centre = np.concatenate([straight_lane(0.0, -40, 0, 10)[:-1], bend])
    xy, off = lanes(centre)
    path_a = np.linspace(0, np.pi / 2, FUT)
    path = np.stack([20.8 * np.cos(path_a) - 20.0, 20.8 * np.sin(path_a)], axis=1)
    assert not motion.lane_changes(np.zeros((1, 2)), path[None], [xy], [off])[0]
    # A road without lanes near the AGENT: no evidence of a lane change either.
    far, foff = lanes(straight_lane(50.0))
    assert not motion.lane_changes(np.zeros((1, 2)), path[None], [far], [foff])[0]


def test_failure_kinds_and_their_order() -> None:
    s, l_, r, st = motion.STRAIGHT, motion.LEFT, motion.RIGHT, motion.STOP
    min_fde = np.array([0.5, 9.0, 4.0, 3.0, 2.5, 3.0, 2.0])
    gt = np.array([l_, s, l_, s, r, l_, s], np.int8)
    preds = np.array([[s, s], [s, s], [s, r], [s, st], [r, s], [s, s], [r, r]], np.int8)
    lane = np.array([False, False, False, True, False, True, False])
    defect = np.array([True, True, False, False, False, False, False])
    codes = failure_codes(min_fde, gt, preds, lane, defect)
    # 0: a hit despite a defect and a missing mode; 1: defect first; 2: left not among the
    # predictions; 3: straight predicted but the GT changes lane; 4: right predicted, endpoint
    # 2.5 m away; 5: the missing mode wins over the lane change; 6: exactly 2 m is not a miss.
    assert codes.tolist() == [HIT, DEFECT, MODE_MISSING, LANE_CHANGE, INACCURATE, MODE_MISSING,
                              HIT]  # fmt: skip
    counts = failure_counts(codes)
    assert list(counts) == [*FAILURE_KINDS, HIT_LABEL]
    assert counts == {"data defect": 1, "mode missing": 2, "lane change": 1,
                      "inaccurate endpoint": 1, HIT_LABEL: 2}  # fmt: skip


def test_worst_is_largest_first_ties_in_scene_order() -> None:
    fde = np.array([1.0, 5.0, 3.0, 5.0, 0.2])
    assert worst(fde, 3).tolist() == [1, 3, 2]
    assert worst(fde, 10).tolist() == [1, 3, 2, 0, 4]
    assert worst(fde, 0).tolist() == []


def test_bins() -> None:
    v = np.array([0.0, 1.99, 2.0, 14.9, 15.0, 40.0, np.nan])
    assert bin_codes(v, (2.0, 5.0, 10.0, 15.0)).tolist() == [0, 0, 1, 3, 4, 4, -1]
    assert bin_labels((2.0, 5.0), "m/s") == ("0–2 m/s", "2–5 m/s", "≥ 5 m/s")
    assert bin_labels((11.0, 21.0), integer=True, low=1) == ("1–10", "11–20", "≥ 21")


def test_slice_rows_average_in_scene_order_and_difference() -> None:
    rng = np.random.default_rng(0)
    a = {"minFDE": rng.random(50) * 5, "MR": (rng.random(50) > 0.5).astype(float)}
    b = {"minFDE": a["minFDE"] - 0.5, "MR": a["MR"]}
    mask = rng.random(50) > 0.3
    got = row("x", mask, {"A": a, "B": b}, ("A", "B"))
    acc = MetricAccumulator(("minFDE", "MR"))
    acc.update({k: v[mask] for k, v in a.items()})
    assert got["scenes"] == int(mask.sum())
    assert got["models"]["A"] == acc.compute()  # the same sums as eval's accumulator
    assert got["difference"]["minFDE"] == pytest.approx(-0.5)
    assert got["difference"]["MR"] == 0.0
    d = (b["minFDE"] - a["minFDE"])[mask]
    assert got["difference_se"]["minFDE"] == pytest.approx(d.std(ddof=1) / np.sqrt(d.size))
    assert got["difference_se"]["MR"] == 0.0  # the same MR on every scene: no noise
    assert mean_metrics(a, np.ones(50, bool))["minFDE"] == sum(a["minFDE"].tolist()) / 50
    assert difference({"m": 1.0}, {"m": 3.0, "n": 1.0}) == {"m": 2.0}


def test_stop_threshold_is_the_index_one() -> None:
    t = np.arange(1, FUT + 1) * DT
    creep = np.stack([np.zeros(FUT), (STOP_SPEED_MPS * 0.8) * t], axis=1)
    roll = np.stack([np.zeros(FUT), (STOP_SPEED_MPS * 1.5 + 1.0) * t], axis=1)
    assert one(creep) == motion.STOP
    assert one(roll) == motion.STRAIGHT


def test_count_bins_come_from_the_scenes() -> None:
    """A dense set (every scene over 41 agents, as the real samples are) still splits into
    quartile bins, none empty; one value gives one bin."""
    from ftgn.modeling.report.slices import count_edges

    rng = np.random.default_rng(0)
    agents = rng.integers(45, 120, 288).astype(np.float64)
    edges = count_edges(agents)
    assert len(edges) == 3 and all(e > agents.min() for e in edges)
    codes = bin_codes(agents, edges)
    assert sorted(set(codes.tolist())) == [0, 1, 2, 3]
    assert min(np.bincount(codes)) >= 288 // 8
    labels = bin_labels(edges, integer=True, low=float(agents.min()))
    assert labels[0].startswith("45–") and labels[-1].startswith("≥ ")
    assert count_edges(np.full(10, 7.0)) == ()
    assert bin_labels((), integer=True, low=7.0) == ("≥ 7",)
