"""Checks of a built scene that several test modules run (the scene tests, the conformance suite)."""

from __future__ import annotations

import numpy as np

from ftgn.pipeline.config import SceneConfig
from ftgn.pipeline.records import SceneRecord

EDGE_DISTANCE_M = SceneConfig().edge_distance_m
"""The agent–lane edge threshold of the default config, which the checks assume."""


def brute_force_edges(s: SceneRecord) -> list[set[tuple[int, int]]]:
    """The spec's edge rule written as plain loops."""
    frames: list[set[tuple[int, int]]] = [set() for _ in range(len(s.obs_time_s))]
    lanes = [s.lane_points(k).astype(np.float64) for k in range(s.num_lanes)]
    for k in range(s.num_agents):
        pts = s.agent_points(k).astype(np.float64)
        fr = s.agent_frame[s.agent_offsets[k] : s.agent_offsets[k + 1]]
        for p, t in zip(pts, fr, strict=True):
            frames[t].add((0, k))
            for lk, w in enumerate(lanes):
                if np.sqrt(((w - p) ** 2).sum(1)).min() < EDGE_DISTANCE_M:
                    frames[t].add((k, s.num_agents + lk))
    return frames


def check_edges(s: SceneRecord) -> None:
    ref = brute_force_edges(s)
    for t in range(len(s.obs_time_s)):
        src, dst = s.edges_at(t)
        got = list(zip(src.tolist(), dst.tolist(), strict=True))
        assert got == sorted(set(got)), "sorted and unique"
        assert all(a <= b for a, b in got)
        assert set(got) == {(min(a, b), max(a, b)) for a, b in ref[t]}
        assert (0, 0) in got
        assert not any(a >= s.num_agents and b >= s.num_agents for a, b in got), "no lane-lane"
        assert all(a == 0 or b >= s.num_agents or a == b == 0 for a, b in got if b < s.num_agents)
