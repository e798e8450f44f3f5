"""Per-scene facts a report slices by, from a batch of scene records (scene frame).

One array per fact, one entry per scene in the given order; the definitions are
:mod:`ftgn.modeling.report.motion`'s (the scene index's for speed, heading change and stops).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from ftgn.modeling.report import motion
from ftgn.pipeline.records import SceneRecord

F64 = npt.NDArray[np.float64]


@dataclass(frozen=True, kw_only=True)
class Facts:
    """Facts of S scenes."""

    city: list[str]
    agents: npt.NDArray[np.int64]
    lanes: npt.NDArray[np.int64]
    speed_mps: F64
    """AGENT speed at the last observed step (the index's ``agent_speed_mps``)."""
    maneuver: npt.NDArray[np.int8]
    speed_change: npt.NDArray[np.int8]
    lane_change: npt.NDArray[np.bool_]
    defect: npt.NDArray[np.bool_]

    @staticmethod
    def concat(parts: Sequence[Facts]) -> Facts:
        return Facts(
            city=[c for p in parts for c in p.city],
            agents=np.concatenate([p.agents for p in parts]),
            lanes=np.concatenate([p.lanes for p in parts]),
            speed_mps=np.concatenate([p.speed_mps for p in parts]),
            maneuver=np.concatenate([p.maneuver for p in parts]),
            speed_change=np.concatenate([p.speed_change for p in parts]),
            lane_change=np.concatenate([p.lane_change for p in parts]),
            defect=np.concatenate([p.defect for p in parts]),
        )


def observed_paths(records: Sequence[SceneRecord]) -> tuple[F64, F64]:
    """((S, T_obs, 2) AGENT positions at each observed frame, NaN where unobserved, (S, T_obs)
    their times)."""
    t_obs = records[0].obs_time_s.shape[0]
    out = np.full((len(records), t_obs, 2), np.nan)
    for i, r in enumerate(records):
        lo, hi = int(r.agent_offsets[0]), int(r.agent_offsets[1])
        out[i, r.agent_frame[lo:hi].astype(np.int64)] = r.agent_xy[lo:hi]
    times = np.stack([r.obs_time_s.astype(np.float64) for r in records])
    return out, times


def last_points(records: Sequence[SceneRecord]) -> tuple[F64, F64]:
    """((S, 2, 2) the AGENT's last two observed points, (S, 2) their times)."""
    xy, t = [], []
    for r in records:
        pts = r.agent_points(0).astype(np.float64)
        lo, hi = int(r.agent_offsets[0]), int(r.agent_offsets[1])
        frames = r.agent_frame[lo:hi].astype(np.int64)
        xy.append(pts[-2:])
        t.append(r.obs_time_s.astype(np.float64)[frames[-2:]])
    return np.stack(xy), np.stack(t)


def scene_facts(records: Sequence[SceneRecord], dt_s: float) -> Facts:
    """:class:`Facts` of ``records`` (scenes with a ground-truth future)."""
    observed, _ = observed_paths(records)
    last2, t2 = last_points(records)
    future = np.stack([r.future_xy.astype(np.float64) for r in records])
    last = last2[:, -1]
    return Facts(
        city=[r.city for r in records],
        agents=np.array([r.num_agents for r in records], np.int64),
        lanes=np.array([r.num_lanes for r in records], np.int64),
        speed_mps=motion.observed_speed_mps(last2, t2),
        maneuver=motion.maneuvers(observed, future, dt_s),
        speed_change=motion.speed_change_codes(observed, future, dt_s),
        lane_change=motion.lane_changes(
            last, future, [r.lane_xy.astype(np.float64) for r in records],
            [r.lane_offsets for r in records],
        ),
        defect=motion.data_defects(last, future, dt_s),
    )  # fmt: skip
