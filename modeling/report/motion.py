"""What the AGENT does in a scene, from its trajectories alone: the report's slice and failure
definitions.

The maneuver is the scene index's (``schemas/derived/scene_index_v1.json``): the heading change from
the last observed heading to the last heading of the future
(:func:`~ftgn.pipeline.cache.index.columns.heading_change_deg`) and the speed over the last W future
steps (:func:`~ftgn.pipeline.cache.index.columns.final_speed_mps`), with the index's turn and stop
thresholds; only the U-turn threshold is added here. The same function classifies a prediction, so
"the right maneuver is among the six" compares like with like. Everything is pure numpy over
scene-frame arrays (float64 metres, ``dt_s`` seconds per step).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from ftgn.pipeline.cache.index.columns import (
    HEADING_WINDOW_STEPS,
    STOP_SPEED_MPS,
    TURN_THRESHOLD_DEG,
    final_speed_mps,
    heading_change_deg,
)

F64 = npt.NDArray[np.float64]
I8 = npt.NDArray[np.int8]

MANEUVERS: tuple[str, ...] = ("straight", "left", "right", "stop", "U-turn", "undefined")
"""Maneuver codes 0..5. stop: the speed over the last W future steps is below the index's
``stop_speed_mps``; else U-turn: |heading change| >= :data:`UTURN_THRESHOLD_DEG`; else left /
right: heading change >= +``turn_threshold_deg`` / <= -``turn_threshold_deg``; else straight;
undefined: the AGENT moves at the end but has no observed heading (it started from rest)."""
STRAIGHT, LEFT, RIGHT, STOP, UTURN, UNDEFINED = range(6)
UTURN_THRESHOLD_DEG = 135.0
"""|heading change| at or above which a (moving) future is a U-turn rather than a turn."""

SPEED_CHANGES: tuple[str, ...] = ("braking", "steady", "accelerating")
"""Speed change codes 0..2: the speed over the last W future steps minus the speed over the
last W observed steps: below -:data:`SPEED_CHANGE_MPS`, within, above +:data:`SPEED_CHANGE_MPS`."""
SPEED_CHANGE_MPS = 2.0
"""A speed change of less than this over the 3 s future (about 0.7 m/s²) counts as steady."""

LANE_CHANGE_LATERAL_M = 2.0
"""Lane change in the ground truth: the AGENT drifts at least this far across its lanes (more
than half a 3.5 m lane, so it ends nearer the neighbour lane's centerline than its own)."""
LANE_MATCH_RADIUS_M = 4.0
"""A future step is matched to the nearest lane segment within this distance ..."""
LANE_MATCH_MAX_ANGLE_DEG = 45.0
"""... whose direction is within this angle of the step's (so crossing lanes never match)."""
MIN_STEP_M = 0.05
"""Steps shorter than this (the AGENT stands) have no direction and add no drift."""

MAX_SPEED_MPS = 40.0
"""Data defect: a ground-truth speed above this (144 km/h, far above urban traffic) ..."""
MAX_ACCEL_MPS2 = 10.0
"""... or a speed change faster than this (about 1 g, beyond a car's braking) over W-step
windows (0.5 s), so the 10 Hz tracking jitter is not mistaken for a defect."""


def observed_speed_mps(xy: F64, t_s: F64) -> F64:
    """(S,) speed over the last two observed points: the index's ``agent_speed_mps``.
    ``xy`` (S, T, 2) observed points (no NaN), ``t_s`` (S, T) their times."""
    dist = np.linalg.norm(xy[:, -1] - xy[:, -2], axis=1)
    dt = t_s[:, -1] - t_s[:, -2]
    out: F64 = np.where(dt > 0, dist / np.where(dt > 0, dt, 1.0), np.nan)
    return out


def maneuver_codes(change_deg: F64, final_speed: F64) -> I8:
    """(S,) :data:`MANEUVERS` codes from heading changes and final speeds (same shapes)."""
    a = np.abs(change_deg)
    with np.errstate(invalid="ignore"):
        code = np.select(
            [final_speed < STOP_SPEED_MPS, np.isnan(change_deg), a >= UTURN_THRESHOLD_DEG,
             change_deg >= TURN_THRESHOLD_DEG, change_deg <= -TURN_THRESHOLD_DEG],
            [STOP, UNDEFINED, UTURN, LEFT, RIGHT],
            STRAIGHT,
        )  # fmt: skip
    return code.astype(np.int8)


def maneuvers(observed: F64, futures: F64, dt_s: float) -> I8:
    """Maneuver of each future after its observed path: ``observed`` (S, T_obs, 2) (NaN where
    unobserved), ``futures`` (S, T, 2) -> (S,), or (S, K, T, 2) predictions -> (S, K)."""
    if futures.ndim == 3:
        change = heading_change_deg(observed, futures)
        return maneuver_codes(change, final_speed_mps(futures, dt_s))
    s, k = futures.shape[:2]
    flat = futures.reshape(s * k, *futures.shape[2:])
    codes = maneuvers(np.repeat(observed, k, axis=0), flat, dt_s)
    return codes.reshape(s, k)


def window_speed(path: F64, dt_s: float) -> F64:
    """(S, T - W) speeds over each W-step window of (S, T, 2) paths (W shortened for short ones)."""
    w = min(HEADING_WINDOW_STEPS, path.shape[1] - 1)
    speed: F64 = np.linalg.norm(path[:, w:] - path[:, :-w], axis=-1) / (w * dt_s)
    return speed


def speed_change_codes(observed: F64, future: F64, dt_s: float) -> I8:
    """(S,) :data:`SPEED_CHANGES` codes: end-of-future minus end-of-observation W-step speed."""
    v0 = window_speed(observed[:, -HEADING_WINDOW_STEPS - 1 :], dt_s)[:, -1]
    dv = final_speed_mps(future, dt_s) - v0
    code = np.where(dv < -SPEED_CHANGE_MPS, 0, np.where(dv > SPEED_CHANGE_MPS, 2, 1))
    return code.astype(np.int8)


def kinematics(last_observed: F64, future: F64, dt_s: float) -> tuple[F64, F64]:
    """(max speed m/s, max |acceleration| m/s²) of each ground truth, the last observed point
    prepended (a jump from the history into the future counts): speeds over W-step windows,
    accelerations between windows W steps apart."""
    path = np.concatenate([last_observed[:, None], future], axis=1)
    v = window_speed(path, dt_s)
    w = min(HEADING_WINDOW_STEPS, v.shape[1] - 1)
    acc = np.abs(v[:, w:] - v[:, :-w]) / (w * dt_s) if w > 0 else np.zeros_like(v)
    return v.max(axis=1), (acc.max(axis=1) if acc.shape[1] else np.zeros(v.shape[0]))


def data_defects(last_observed: F64, future: F64, dt_s: float) -> npt.NDArray[np.bool_]:
    """(S,) ground truths beyond :data:`MAX_SPEED_MPS` or :data:`MAX_ACCEL_MPS2`."""
    vmax, amax = kinematics(last_observed, future, dt_s)
    out: npt.NDArray[np.bool_] = (vmax > MAX_SPEED_MPS) | (amax > MAX_ACCEL_MPS2)
    return out


def lane_drift_m(path: F64, lane_xy: F64, lane_offsets: npt.NDArray[np.integer]) -> float:
    """Signed drift (m, left positive) of one (T, 2) path across its lanes: each step's
    component perpendicular to the lane segment it matches (the nearest within
    :data:`LANE_MATCH_RADIUS_M` whose direction is within :data:`LANE_MATCH_MAX_ANGLE_DEG`),
    summed. Following a lane, curved or not, drifts ~0; a lane change drifts a lane width.
    Steps with no matching lane, or shorter than :data:`MIN_STEP_M`, add nothing."""
    off = np.asarray(lane_offsets, np.int64)
    starts = np.concatenate([np.arange(off[k], off[k + 1] - 1) for k in range(off.shape[0] - 1)]
                            + [np.zeros(0, np.int64)])  # fmt: skip
    if starts.size == 0 or path.shape[0] < 2:
        return 0.0
    a, b = lane_xy[starts], lane_xy[starts + 1]
    seg = b - a
    seg_len = np.maximum(np.linalg.norm(seg, axis=1), 1e-9)
    u = seg / seg_len[:, None]  # (M, 2)
    step = np.diff(path, axis=0)  # (T-1, 2)
    step_len = np.linalg.norm(step, axis=1)
    mid = (path[1:] + path[:-1]) / 2
    rel = mid[:, None] - a[None]  # (T-1, M, 2)
    along = np.clip((rel * u[None]).sum(-1), 0.0, seg_len[None])
    dist = np.linalg.norm(rel - along[..., None] * u[None], axis=-1)
    cos = (step @ u.T) / np.maximum(step_len, 1e-9)[:, None]
    ok = (dist <= LANE_MATCH_RADIUS_M) & (cos >= np.cos(np.radians(LANE_MATCH_MAX_ANGLE_DEG)))
    dist = np.where(ok, dist, np.inf)
    best = np.argmin(dist, axis=1)
    rows = np.arange(step.shape[0])
    matched = ok[rows, best] & (step_len >= MIN_STEP_M)
    ub = u[best]
    across = ub[:, 0] * step[:, 1] - ub[:, 1] * step[:, 0]
    return float(np.where(matched, across, 0.0).sum())


def lane_changes(
    last_observed: F64, future: F64, lane_xy: list[F64], lane_offsets: list[npt.NDArray[np.integer]]
) -> npt.NDArray[np.bool_]:
    """(S,) ground truths (last observed point prepended) drifting at least
    :data:`LANE_CHANGE_LATERAL_M` across their scene's lanes (:func:`lane_drift_m`)."""
    path = np.concatenate([last_observed[:, None], future], axis=1)
    drift = np.array([lane_drift_m(path[i], lane_xy[i], lane_offsets[i])
                      for i in range(path.shape[0])])  # fmt: skip
    out: npt.NDArray[np.bool_] = np.abs(drift) >= LANE_CHANGE_LATERAL_M
    return out
