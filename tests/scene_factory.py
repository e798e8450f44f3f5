"""Random valid :class:`SceneRecord`s for model and collate tests (numpy only, no files).

A scene follows the record's contract and FTGN_SPEC §1.6: the AGENT (node 0) is observed at every
frame and ends at the origin heading +y; the AV and OTHERS are observed at random frame subsets
(>= 2 frames); lanes have 2..10 waypoints, ascending ids; edges per frame are the AGENT self-loop,
AGENT-agent for every agent present at the frame, and agent-lane when some waypoint is closer than
2 m; each stored once as (src <= dst), sorted and unique.
"""

from __future__ import annotations

import numpy as np

from ftgn.modeling.collate import Sample
from ftgn.pipeline.records import AgentKind, SceneRecord, default_track_labels
from ftgn.pipeline.vectors import vectorize

EDGE_DISTANCE_M = 2.0
FRAME_PERIOD_S = 0.1


def _agent_tracks(
    rng: np.random.Generator, num_agents: int, obs_steps: int, future_steps: int
) -> tuple[list[np.ndarray], list[np.ndarray], np.ndarray]:
    """(frames per agent, (n, 2) positions per agent, (T_fut, 2) AGENT future)."""
    speed = rng.uniform(0.5, 2.0)
    t = np.arange(obs_steps + future_steps) - (obs_steps - 1)
    agent = np.stack([0.02 * rng.standard_normal(t.shape), speed * t * 1.0], axis=-1)
    agent[obs_steps - 1] = 0.0
    frames = [np.arange(obs_steps)]
    tracks = [agent[:obs_steps]]
    for k in range(1, num_agents):
        if k == 1:
            f = np.arange(obs_steps)
        else:
            count = int(rng.integers(2, obs_steps + 1))
            f = np.sort(rng.choice(obs_steps, size=count, replace=False))
        start = rng.uniform(-8.0, 8.0, size=2)
        vel = rng.uniform(-1.5, 1.5, size=2)
        tracks.append(start + vel * f[:, None] + 0.05 * rng.standard_normal((f.shape[0], 2)))
        frames.append(f)
    return frames, tracks, agent[obs_steps:]


def _lanes(
    rng: np.random.Generator, num_lanes: int, anchors: np.ndarray, min_points: int, max_points: int
) -> list[np.ndarray]:
    lanes = []
    for _ in range(num_lanes):
        n = int(rng.integers(min_points, max_points + 1))
        start = anchors[rng.integers(anchors.shape[0])] + rng.uniform(-3.0, 3.0, size=2)
        heading = rng.uniform(0, 2 * np.pi)
        step = rng.uniform(0.8, 2.5) * np.array([np.cos(heading), np.sin(heading)])
        lanes.append(start + step * np.arange(n)[:, None])
    return lanes


def _edges(
    frames: list[np.ndarray], tracks: list[np.ndarray], lanes: list[np.ndarray], obs_steps: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    num_agents = len(tracks)
    lane_pts = np.concatenate(lanes) if lanes else np.zeros((0, 2))
    lane_of_pt = np.repeat(np.arange(len(lanes)), [lane.shape[0] for lane in lanes])
    per_frame: list[set[tuple[int, int]]] = [set() for _ in range(obs_steps)]
    for k, (f, xy) in enumerate(zip(frames, tracks, strict=True)):
        for frame, p in zip(f, xy, strict=True):
            edges = per_frame[int(frame)]
            edges.add((0, k))  # AGENT self-loop (k = 0) and AGENT-agent
            near = np.linalg.norm(lane_pts - p, axis=1) < EDGE_DISTANCE_M
            for lane in np.unique(lane_of_pt[near]):
                edges.add((k, num_agents + int(lane)))
    offsets = np.zeros(obs_steps + 1, np.int32)
    src, dst = [], []
    for t, edges in enumerate(per_frame):
        pairs = sorted(edges)
        offsets[t + 1] = offsets[t] + len(pairs)
        src += [a for a, _ in pairs]
        dst += [b for _, b in pairs]
    return offsets, np.array(src, np.int16), np.array(dst, np.int16)


def make_scene(
    rng: np.random.Generator,
    *,
    num_agents: int = 3,
    num_lanes: int = 5,
    obs_steps: int = 20,
    future_steps: int = 30,
    min_lane_points: int = 2,
    max_lane_points: int = 10,
    scene_id: str = "synthetic",
) -> SceneRecord:
    """A random scene with ``num_agents`` >= 1 agents and ``num_lanes`` lanes."""
    frames, tracks, future = _agent_tracks(rng, num_agents, obs_steps, future_steps)
    lanes = _lanes(rng, num_lanes, np.concatenate(tracks), min_lane_points, max_lane_points)
    edge_offsets, edge_src, edge_dst = _edges(frames, tracks, lanes, obs_steps)
    kinds = [AgentKind.AGENT, AgentKind.AV] + [AgentKind.OTHERS] * (num_agents - 2)
    agent_offsets = np.zeros(num_agents + 1, np.int32)
    np.cumsum([f.shape[0] for f in frames], out=agent_offsets[1:])
    lane_offsets = np.zeros(num_lanes + 1, np.int32)
    np.cumsum([lane.shape[0] for lane in lanes], out=lane_offsets[1:])
    jitter = rng.uniform(-1e-3, 1e-3, size=obs_steps)
    obs_time = np.arange(obs_steps) * FRAME_PERIOD_S + np.where(np.arange(obs_steps) > 0, jitter, 0)
    return SceneRecord(
        scene_id=scene_id,
        split="train",
        city="MIA",
        origin_city_xy=rng.uniform(-1000, 1000, size=2),
        rotation_rad=float(rng.uniform(-np.pi, np.pi)),
        start_timestamp_s=float(rng.uniform(0, 1e9)),
        obs_time_s=obs_time.astype(np.float32),
        agent_kind=np.array(kinds[:num_agents], np.int8),
        agent_object_type=default_track_labels(np.array(kinds[:num_agents]))[0],
        agent_category=default_track_labels(np.array(kinds[:num_agents]))[1],
        agent_track_id=tuple(
            ["AGENT", "AV"][:num_agents] + [f"t{k}" for k in range(2, num_agents)]
        ),
        agent_offsets=agent_offsets,
        agent_xy=np.concatenate(tracks).astype(np.float32),
        agent_frame=np.concatenate(frames).astype(np.uint8),
        lane_id=np.sort(rng.choice(10**6, size=num_lanes, replace=False)).astype(np.int64),
        lane_offsets=lane_offsets,
        lane_xy=(np.concatenate(lanes) if lanes else np.zeros((0, 2))).astype(np.float32),
        lane_turn=rng.integers(-1, 2, size=num_lanes).astype(np.int8),
        lane_intersection=rng.choice([-1, 1], size=num_lanes).astype(np.int8),
        lane_traffic_control=rng.choice([-1, 1], size=num_lanes).astype(np.int8),
        future_xy=future.astype(np.float32),
        edge_offsets=edge_offsets,
        edge_src=edge_src,
        edge_dst=edge_dst,
    )


def make_sample(
    rng: np.random.Generator,
    *,
    num_agents: int = 3,
    num_lanes: int = 5,
    min_lane_points: int = 2,
    max_lane_points: int = 10,
    scene_id: str = "synthetic",
) -> Sample:
    """A :class:`Sample` of a random scene (unaugmented: future = the scene's future)."""
    scene = make_scene(
        rng,
        num_agents=num_agents,
        num_lanes=num_lanes,
        min_lane_points=min_lane_points,
        max_lane_points=max_lane_points,
        scene_id=scene_id,
    )
    return Sample(scene=scene, vectors=vectorize(scene), future_xy=scene.future_xy, variant=0)


def benchmark_samples(
    seed: int = 0,
    *,
    batch: int = 64,
    agents: tuple[int, int] = (10, 20),
    lanes: tuple[int, int] = (120, 180),
) -> list[Sample]:
    """A training-size batch: agents and lanes (10 waypoints each) uniform in the given ranges."""
    rng = np.random.default_rng(seed)
    return [
        make_sample(
            rng,
            num_agents=int(rng.integers(agents[0], agents[1] + 1)),
            num_lanes=int(rng.integers(lanes[0], lanes[1] + 1)),
            min_lane_points=10,
            scene_id=f"bench-{i}",
        )
        for i in range(batch)
    ]
