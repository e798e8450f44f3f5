"""Constant-velocity baseline: the floor any learned forecaster must beat.

The velocity is the mean over the last ``window`` observed steps, i.e. the displacement between the
last observed point and the point ``window`` steps earlier divided by the time between them (the
per-step velocities telescope). With observation times it divides by the true elapsed time, so the
CSV timestamp jitter does not bias the speed. Positions are extrapolated from the last observed
point every ``dt_s`` seconds. Fewer than ``window + 1`` points use all of them; a single point has
zero velocity. Everything is float64, in whatever frame the input is (scene frame for records).
"""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np
import numpy.typing as npt

from ftgn.modeling.metrics import ARGOVERSE_K
from ftgn.pipeline.config import AV1_FUTURE_STEPS, FRAME_RATE_HZ

F64 = npt.NDArray[np.float64]

DEFAULT_DT_S = 1.0 / FRAME_RATE_HZ
"""Argoverse sampling period (10 Hz): 0.1 s."""
DEFAULT_WINDOW = 10
"""Steps averaged for the velocity: the last 1 s at 10 Hz."""


class AgentTrackSource(Protocol):
    """What :func:`constant_velocity_for_scene` needs from a :class:`SceneRecord`."""

    @property
    def obs_time_s(self) -> Any:
        """(T_obs,) relative time (s) of each observed frame."""
        ...

    @property
    def agent_frame(self) -> Any:
        """(Pa,) observed frame index of each agent point."""
        ...

    @property
    def agent_offsets(self) -> Any:
        """(A + 1,) point offsets of each agent."""
        ...

    def agent_points(self, k: int) -> Any:
        """The (n, 2) points of agent ``k``, oldest first."""
        ...


def _check(future_steps: int, dt_s: float, window: int) -> None:
    if future_steps < 0 or window < 1 or not dt_s > 0:
        raise ValueError(
            f"need future_steps >= 0, window >= 1, dt_s > 0; got {future_steps}, {window}, {dt_s}"
        )


def constant_velocity(
    agent_xy_obs: npt.ArrayLike,
    future_steps: int = AV1_FUTURE_STEPS,
    dt_s: float = DEFAULT_DT_S,
    window: int = DEFAULT_WINDOW,
    obs_time_s: npt.ArrayLike | None = None,
) -> F64:
    """Extrapolate one track: (T_obs, 2) observed positions -> (future_steps, 2) future positions.

    ``obs_time_s`` (T_obs,), if given, are the observation times used for the velocity; otherwise
    the points are taken as ``dt_s`` apart.
    """
    xy = np.asarray(agent_xy_obs, dtype=np.float64)
    if xy.ndim != 2 or xy.shape[1] != 2 or xy.shape[0] < 1:
        raise ValueError(f"agent_xy_obs must be (T_obs >= 1, 2), got {xy.shape}")
    if obs_time_s is not None and np.shape(obs_time_s) != (xy.shape[0],):
        raise ValueError(f"obs_time_s must be ({xy.shape[0]},), got {np.shape(obs_time_s)}")
    one: F64 = constant_velocity_batch(xy[None], future_steps, dt_s, window, obs_time_s)[0]
    return one


def constant_velocity_batch(
    agent_xy_obs: npt.ArrayLike,
    future_steps: int = AV1_FUTURE_STEPS,
    dt_s: float = DEFAULT_DT_S,
    window: int = DEFAULT_WINDOW,
    obs_time_s: npt.ArrayLike | None = None,
) -> F64:
    """Batched :func:`constant_velocity`: (B, T_obs, 2) -> (B, future_steps, 2).

    All tracks share T_obs (fully observed, as the Argoverse AGENT is); ``obs_time_s`` is
    (T_obs,) or (B, T_obs). Equal to calling :func:`constant_velocity` per track.
    """
    _check(future_steps, dt_s, window)
    xy = np.asarray(agent_xy_obs, dtype=np.float64)
    if xy.ndim != 3 or xy.shape[2] != 2 or xy.shape[1] < 1:
        raise ValueError(f"agent_xy_obs must be (B, T_obs >= 1, 2), got {xy.shape}")
    b, n = xy.shape[:2]
    w = min(window, n - 1)
    vel = np.zeros((b, 2), np.float64)
    if w > 0:
        if obs_time_s is None:
            elapsed = np.full(b, w * dt_s)
        else:
            t = np.broadcast_to(np.asarray(obs_time_s, dtype=np.float64), (b, n))
            elapsed = t[:, -1] - t[:, -1 - w]
            if not np.all(elapsed > 0):
                raise ValueError("observation times must increase")
        vel = (xy[:, -1] - xy[:, -1 - w]) / elapsed[:, None]
    steps = dt_s * np.arange(1, future_steps + 1, dtype=np.float64)
    return xy[:, -1, None, :] + steps[None, :, None] * vel[:, None, :]


def replicate_k(traj: npt.ArrayLike, k: int = ARGOVERSE_K) -> tuple[F64, F64]:
    """K-copy form for K-mode evaluation/export: ((K, T, 2) identical copies, (K,) all 1/K).

    The metrics then pick copy 0 (first minimum on an exact tie) with p~ = 1/K, so minADE/minFDE/MR
    equal the K=1 numbers while the p- and brier- metrics pay for the uniform confidence.
    """
    if k < 1:
        raise ValueError(f"k must be >= 1, got {k}")
    t = np.asarray(traj, dtype=np.float64)
    return np.repeat(t[None], k, axis=0), np.full(k, 1.0 / k)


def constant_velocity_for_scene(
    record: AgentTrackSource,
    future_steps: int = AV1_FUTURE_STEPS,
    dt_s: float = DEFAULT_DT_S,
    window: int = DEFAULT_WINDOW,
    k: int = 1,
) -> tuple[F64, F64]:
    """AGENT (node 0) baseline of one scene, in the scene frame.

    Uses the AGENT's observed points and their times ``obs_time_s[agent_frame]``. Returns
    ((k, future_steps, 2), (k,) uniform probabilities); map to the city frame with
    ``record.to_city`` before export.
    """
    xy = np.asarray(record.agent_points(0), dtype=np.float64)
    lo, hi = int(record.agent_offsets[0]), int(record.agent_offsets[1])
    frames = np.asarray(record.agent_frame[lo:hi], dtype=np.int64)
    times = np.asarray(record.obs_time_s, dtype=np.float64)[frames]
    traj = constant_velocity(xy, future_steps, dt_s, window, obs_time_s=times)
    return replicate_k(traj, k)
