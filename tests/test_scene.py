"""Scene building: FTGN_SPEC §7 invariants, rigid-transform properties, brute-force references."""

from __future__ import annotations

import subprocess
import sys
from dataclasses import replace
from pathlib import Path
from typing import cast

import numpy as np
import numpy.typing as npt
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scene_checks import check_edges

from ftgn.pipeline.av1.sequence import read_sequence
from ftgn.pipeline.config import SceneConfig
from ftgn.pipeline.format_registry import get_format
from ftgn.pipeline.graph import temporal_edges
from ftgn.pipeline.maps import LaneIndex
from ftgn.pipeline.records import AgentKind, LaneTable, RawSequence, SceneRecord, rotation_matrix
from ftgn.pipeline.scene import build_scene, normalize
from ftgn.pipeline.vectors import AGENT_COL, LANE_COL, vectorize

CFG = SceneConfig()
TinyScene = tuple[RawSequence, LaneIndex, SceneRecord]


@pytest.fixture(scope="module")
def tiny_scene(tiny_root: Path, tiny_maps: Path) -> TinyScene:
    raw = read_sequence(tiny_root / "train" / "data" / "101.csv", "train", CFG)
    av1 = get_format("av1")
    index = av1.open_maps(av1.map_files(tiny_maps))["MIA"]
    return raw, index, build_scene(raw, index, "train", CFG)


def test_scene_stages_and_map_store_know_no_format() -> None:
    """Scene building, the map store and the shared sequence checks import no format's reader:
    a format hands them a validated sequence and a lane loader."""
    code = (
        "import sys, ftgn.pipeline.maps, ftgn.pipeline.scene, ftgn.pipeline.tracks; "
        "print(sorted(m for m in sys.modules if m.startswith('ftgn.pipeline.')))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    loaded = out.stdout
    assert "ftgn.pipeline.maps" in loaded
    assert not any(f"ftgn.pipeline.{name}" in loaded for name in ("av1", "av2", "format_registry"))


# ----------------------------------------------------------------------------- invariants


def test_agent_at_origin_heading_plus_y(tiny_scene: TinyScene) -> None:
    _, _, s = tiny_scene
    agent = s.agent_points(0)
    assert agent.shape == (20, 2)
    assert np.allclose(agent[-1], 0.0, atol=1e-6)
    d = agent[-2] + agent[-1] - agent[-6] - agent[-5]
    assert abs(d[0]) < 1e-4 and d[1] > 0
    assert s.future_xy.shape == (30, 2) and s.future_xy[-1, 1] > 0


def test_inverse_transform_recovers_city(tiny_scene: TinyScene) -> None:
    raw, _, s = tiny_scene
    seq = normalize(raw, CFG)
    back = s.to_city(seq.agent_xy)
    assert np.abs(back - seq.agent_city_xy).max() < 1e-9
    assert np.abs(s.to_city(s.agent_xy) - seq.agent_city_xy).max() < 1e-5
    agent_city = raw.city_xy[: raw.track_offsets[1]]
    assert np.abs(s.to_city(s.future_xy) - agent_city[20:]).max() < 1e-5


def test_agent_order_and_dropped_single_point_track(tiny_scene: TinyScene) -> None:
    raw, _, s = tiny_scene
    assert s.agent_kind.tolist() == [
        AgentKind.AGENT,
        AgentKind.AV,
        AgentKind.OTHERS,
        AgentKind.OTHERS,
    ]
    # The track seen once (step 3) is dropped; the one seen at steps 10-11 is kept.
    assert raw.track_ids[2] not in s.agent_track_id
    assert np.diff(s.agent_offsets).tolist() == [20, 20, 16, 2]


def test_vectors_chain_and_layout(tiny_scene: TinyScene) -> None:
    _, _, s = tiny_scene
    v = vectorize(s)
    off = v.polyline_offsets
    agent = v.values[off[0] : off[1]]
    assert agent.shape[0] == 19
    assert np.array_equal(agent[:-1, [AGENT_COL["end_x"], AGENT_COL["end_y"]]],
                          agent[1:, [AGENT_COL["start_x"], AGENT_COL["start_y"]]])  # fmt: skip
    assert agent[:, AGENT_COL["is_agent"]].all() and not agent[:, AGENT_COL["is_av"]].any()
    assert agent[:, AGENT_COL["step_index"]].tolist() == list(range(1, 20))
    for k in range(s.num_agents, s.num_nodes):
        lane = v.values[off[k] : off[k + 1]]
        start = lane[:, [LANE_COL["start_x"], LANE_COL["start_y"]]]
        end = lane[:, [LANE_COL["end_x"], LANE_COL["end_y"]]]
        pre = lane[:, [LANE_COL["prepre_x"], LANE_COL["prepre_y"]]]
        assert np.array_equal(end[:-1], start[1:])
        assert np.allclose(pre[0], 2 * start[0] - end[0])
        assert np.array_equal(pre[1:], start[:-1])
        assert (lane[:, LANE_COL["polyline_index"]] == k).all()
        assert (lane[:, LANE_COL["lane_flag"]] == 1).all()
    wide = v.wide()
    assert wide.shape == (v.values.shape[0], 128)
    assert np.array_equal(wide[:, 127], v.values[:, LANE_COL["start_x"]])


def test_lanes_sorted_by_id_with_attributes(tiny_scene: TinyScene) -> None:
    _, _index, s = tiny_scene
    assert np.all(np.diff(s.lane_id) > 0)
    assert set(s.lane_intersection.tolist()) <= {-1, 1}
    turn = dict(zip(s.lane_id.tolist(), s.lane_turn.tolist(), strict=True))
    assert turn.get(9600900) == 1  # the RIGHT turn lane


def boxes_hit(b: np.ndarray, xy: np.ndarray, r: float) -> np.ndarray:
    """(C,) the lane query's definition, over every box and every point at once."""
    x, y = xy[:, :1], xy[:, 1:]
    hit: np.ndarray = (
        (b[:, 0] <= x + r) & (b[:, 2] >= x - r) & (b[:, 1] <= y + r) & (b[:, 3] >= y - r)
    ).any(0)
    return hit


def test_lane_query_matches_brute_force(tiny_scene: TinyScene) -> None:
    raw, index, s = tiny_scene
    seq = normalize(raw, CFG)
    hit = boxes_hit(index.bboxes, seq.agent_city_xy, CFG.lane_query_radius_m)
    assert np.array_equal(index.table.lane_id[hit], s.lane_id)


@settings(
    max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    seed=st.integers(0, 2**32 - 1),
    points=st.integers(1, 400),
    radius=st.sampled_from([0.5, 5.0, 50.0]),
    on_edge=st.floats(0.0, 1.0),
)
def test_lane_query_two_passes_equal_one(
    tiny_scene: TinyScene, seed: int, points: int, radius: float, on_edge: float
) -> None:
    """The query's sample-then-rest passes give what one pass over every point gives, with
    points placed exactly on the edge of a box's ±radius square (the comparisons' boundary)."""
    _, index, _ = tiny_scene
    rng = np.random.default_rng(seed)
    b = index.bboxes
    lo, hi = b[:, :2].min(0) - 2 * radius, b[:, 2:].max(0) + 2 * radius
    xy = lo + rng.random((points, 2)) * (hi - lo)
    edge = rng.random(points) < on_edge  # x on a box edge +- radius, y inside its y-span
    box = rng.integers(0, b.shape[0], points)
    side = rng.integers(0, 2, points)
    xy[edge, 0] = np.where(side[edge] == 0, b[box[edge], 0] - radius, b[box[edge], 2] + radius)
    xy[edge, 1] = b[box[edge], 1] + rng.random(int(edge.sum())) * (
        b[box[edge], 3] - b[box[edge], 1]
    )
    assert np.array_equal(index.query(xy, radius), np.flatnonzero(boxes_hit(b, xy, radius)))


# ----------------------------------------------------------------------------- edges


def test_edges_match_brute_force(tiny_scene: TinyScene) -> None:
    check_edges(tiny_scene[2])


# ----------------------------------------------------------------------------- properties


@st.composite
def scenario(draw: st.DrawFn) -> tuple[RawSequence, LaneTable]:
    """A random sequence and a map whose lanes all lie within 45 m of the AGENT's path, so the
    axis-aligned lane query selects all of them in any rotated frame."""
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    n_others = draw(st.integers(0, 5))
    t = cast(npt.NDArray[np.float64], np.arange(50) * 0.1)
    heading = rng.uniform(-np.pi, np.pi)
    speed = draw(st.floats(0.5, 15.0))
    yaw_rate = rng.uniform(-0.2, 0.2)
    ang = heading + yaw_rate * t
    agent = np.cumsum(np.stack([np.cos(ang), np.sin(ang)], 1) * speed * 0.1, 0) + rng.uniform(
        1000, 3000, 2
    )
    tracks = [(AgentKind.AGENT, agent, np.arange(50))]
    tracks.append(
        (AgentKind.AV, agent + rng.normal(0, 8, 2) + rng.normal(0, 0.1, (50, 2)), np.arange(50))
    )
    for _ in range(n_others):
        lo = int(rng.integers(0, 18))
        hi = int(rng.integers(lo + 1, 50))
        frames = np.arange(lo, hi)
        pos = agent[frames] + rng.normal(0, 15, 2) + rng.normal(0, 0.2, (frames.size, 2))
        tracks.append((AgentKind.OTHERS, pos, frames))
    kind = np.array([k for k, _, _ in tracks], np.int8)
    offsets = np.zeros(len(tracks) + 1, np.int32)
    np.cumsum([f.size for _, _, f in tracks], out=offsets[1:])
    raw = RawSequence(
        sequence_id="1", city="MIA", start_timestamp_s=100.0, frame_time_s=t,
        track_ids=tuple(f"t{i}" for i in range(len(tracks))), track_kind=kind, track_offsets=offsets,
        frame=np.concatenate([f for _, _, f in tracks]).astype(np.int16),
        city_xy=np.concatenate([p for _, p, _ in tracks]),
    )  # fmt: skip
    n_lanes = draw(st.integers(1, 12))
    pts, counts = [], []
    for _ in range(n_lanes):
        m = int(rng.integers(2, 11))
        start = agent[int(rng.integers(0, 20))] + rng.uniform(-30, 30, 2)  # near an observed point
        step = rng.normal(0, 3, 2)
        pts.append(start + np.arange(m)[:, None] * step)
        counts.append(m)
    ids = np.sort(rng.choice(10_000_000, n_lanes, replace=False)).astype(np.int64)
    off = np.zeros(n_lanes + 1, np.int32)
    np.cumsum(counts, out=off[1:])
    empty = np.zeros(n_lanes + 1, np.int32)
    table = LaneTable(
        city="MIA", lane_id=ids, centerline_offsets=off, centerline_xy=np.concatenate(pts),
        turn_direction=rng.integers(-1, 2, n_lanes).astype(np.int8),
        is_intersection=rng.random(n_lanes) < 0.3, has_traffic_control=rng.random(n_lanes) < 0.3,
        l_neighbor=np.full(n_lanes, -1), r_neighbor=np.full(n_lanes, -1),
        predecessor_offsets=empty, predecessors=np.zeros(0, np.int64),
        successor_offsets=empty, successors=np.zeros(0, np.int64),
    )  # fmt: skip
    return raw, table


def transformed(
    raw: RawSequence, table: LaneTable, theta: float, shift: np.ndarray
) -> tuple[RawSequence, LaneTable]:
    r = rotation_matrix(theta)
    return (
        replace(raw, city_xy=raw.city_xy @ r.T + shift),
        replace(table, centerline_xy=table.centerline_xy @ r.T + shift),
    )


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(scenario(), st.floats(-np.pi, np.pi), st.tuples(st.floats(-500, 500), st.floats(-500, 500)))
def test_rigid_transform_gives_same_scene(
    data: tuple[RawSequence, LaneTable], theta: float, shift: tuple[float, float]
) -> None:
    raw, table = data
    a = build_scene(raw, LaneIndex.build(table), "train", CFG)
    raw2, table2 = transformed(raw, table, theta, np.array(shift))
    b = build_scene(raw2, LaneIndex.build(table2), "train", CFG)
    assert np.array_equal(a.lane_id, b.lane_id) and a.num_lanes == table.lane_id.shape[0]
    for name in ("agent_xy", "lane_xy", "future_xy"):
        assert np.abs(getattr(a, name) - getattr(b, name)).max() < 1e-5, name
    assert np.array_equal(a.edge_offsets, b.edge_offsets)
    assert np.array_equal(a.edge_src, b.edge_src) and np.array_equal(a.edge_dst, b.edge_dst)
    # The inverse transform of each scene recovers its own raw coordinates.
    seq = normalize(raw2, CFG)
    assert np.abs(b.to_city(seq.agent_xy) - seq.agent_city_xy).max() < 1e-9
    check_edges(b)


@settings(max_examples=25, deadline=None)
@given(scenario(), st.integers(0, 3))
def test_quarter_turns_keep_lane_selection_on_real_maps(
    data: tuple[RawSequence, LaneTable], quarter: int
) -> None:
    """With arbitrary lanes the axis-aligned query is invariant under 90° turns only."""
    raw, table = data
    a = build_scene(raw, LaneIndex.build(table), "train", replace(CFG, lane_query_radius_m=5.0))
    raw2, table2 = transformed(raw, table, quarter * np.pi / 2, np.array([17.0, -3.0]))
    b = build_scene(raw2, LaneIndex.build(table2), "train", replace(CFG, lane_query_radius_m=5.0))
    assert np.array_equal(a.lane_id, b.lane_id)


def test_edges_function_directly_handles_no_lanes() -> None:
    xy = np.array([[0.0, 0.0], [1.0, 0.0], [5.0, 5.0], [6.0, 5.0]])
    off, src, dst = temporal_edges(
        xy, np.array([0, 2, 4], np.int32), np.array([0, 1, 0, 1], np.uint8),
        np.zeros((0, 2)), np.zeros(1, np.int32), CFG,
    )  # fmt: skip
    assert off.tolist()[:3] == [0, 2, 4]
    assert list(zip(src.tolist(), dst.tolist(), strict=True)) == [(0, 0), (0, 1), (0, 0), (0, 1)]


# Agent points, lane waypoints, lane offsets.
PointsAndLanes = tuple[npt.NDArray[np.float64], npt.NDArray[np.float64], npt.NDArray[np.int32]]


@st.composite
def points_and_lanes(draw: st.DrawFn) -> PointsAndLanes:
    """Agent points and lane waypoints on and around the grid cells of the pair search, many at
    distances within a rounding error of ``edge_distance_m``."""
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    d = CFG.edge_distance_m
    scale = draw(st.sampled_from([1.0, 1.01 * d, 1e3]))
    n_lanes = draw(st.integers(1, 8))
    counts = rng.integers(1, 12, n_lanes)
    lane_xy = np.round(rng.uniform(-20, 20, (int(counts.sum()), 2)) / scale) * scale
    offsets = np.concatenate([[0], np.cumsum(counts)]).astype(np.int32)
    # Each point: a waypoint moved by exactly d (or a hair less or more) along an axis or a
    # diagonal, or a random point.
    n = draw(st.integers(1, 40))
    base = lane_xy[rng.integers(0, lane_xy.shape[0], n)]
    ang = rng.choice([0.0, np.pi / 2, np.pi / 4, rng.uniform(0, 2 * np.pi)], n)
    r = d * rng.choice([1.0, 1 - 1e-15, 1 + 1e-15, 0.5, 2.0], n)
    pts = base + np.stack([np.cos(ang), np.sin(ang)], 1) * r[:, None]
    far = rng.random(n) < 0.2
    pts[far] = rng.uniform(-25, 25, (int(far.sum()), 2))
    shift = draw(st.sampled_from([0.0, 4321.5, -2.0e5]))
    return pts + shift, lane_xy + shift, offsets


@settings(max_examples=200, deadline=None)
@given(points_and_lanes())
def test_agent_lane_pairs_are_the_brute_force_pairs(case: PointsAndLanes) -> None:
    """The grid search finds exactly the (point, lane) pairs of the all-pairs test
    ``dx**2 + dy**2 < d**2``, also at distances within a rounding error of d."""
    from ftgn.pipeline.graph import _agent_lane_pairs

    pts, lane_xy, offsets = case
    d = CFG.edge_distance_m
    got_p, got_l = _agent_lane_pairs(pts, lane_xy, offsets, d)
    lane_of = np.repeat(np.arange(offsets.shape[0] - 1), np.diff(offsets))
    d2 = ((lane_xy[None, :, :] - pts[:, None, :]) ** 2).sum(-1)
    want_p, want_w = np.nonzero(d2 < d * d)
    want = set(zip(want_p.tolist(), lane_of[want_w].tolist(), strict=True))
    assert set(zip(got_p.tolist(), got_l.tolist(), strict=True)) == want
