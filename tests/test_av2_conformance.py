"""ftgn's Argoverse 2 reader, map reader and metrics against the ``av2`` package.

For every AV2 scenario the tests have (the real sample in ``../shared/data/av2`` and scenarios
of ``ftgn-prep synth --format av2``): tracks, object types, categories, focal track and
timestamps equal ``load_argoverse_scenario_parquet``'s, and the lanes, their types, flags, links,
centerlines and crossings equal ``ArgoverseStaticMap.from_json``'s. The AV2 metrics equal
``av2.datasets.motion_forecasting.eval.metrics`` to 1e-9 on random and edge-case inputs.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from av2_reference import av2_module
from av2_sample import SCENARIO_ID

from ftgn.modeling.metrics_av2 import AV2_KEYS, av2_batch_metrics
from ftgn.pipeline.av2.map import map_file_for, read_map
from ftgn.pipeline.av2.scenario import read_scenario
from ftgn.pipeline.config import av2_scene_config
from ftgn.pipeline.records import ObjectType, TrackCategory

CFG = av2_scene_config()
SYNTH_CASES = [f"synth-{split}-{i}" for split in ("train", "val", "test") for i in range(2)]


@pytest.fixture(scope="module")
def av2_synth_raw(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from ftgn.pipeline.av2.synth import Av2SynthConfig, write_av2_dataset

    out = tmp_path_factory.mktemp("av2synth") / "raw"
    write_av2_dataset(out, Av2SynthConfig(scenes=20, seed=3))
    return out


def _scenario(case: str, shared_data: Path, synth: Path) -> tuple[Path, str]:
    """(scenario parquet, split) of a case name."""
    if case == "real":
        d = shared_data / "av2" / SCENARIO_ID
        if not d.is_dir():
            pytest.skip(f"the AV2 sample is not at {d} (see shared/data/README.md)")
        return d / f"scenario_{SCENARIO_ID}.parquet", "val"
    _, split, i = case.split("-")
    files = sorted((synth / split).glob("*/scenario_*.parquet"))
    return files[int(i)], split


CASES = ["real", *SYNTH_CASES]


@pytest.fixture(params=CASES)
def scenario_case(
    request: pytest.FixtureRequest, shared_data: Path, av2_synth_raw: Path
) -> tuple[Path, str]:
    return _scenario(request.param, shared_data, av2_synth_raw)


# ----------------------------------------------------------------------------- reader


def test_scenario_reader_matches_av2(scenario_case: tuple[Path, str]) -> None:
    ser = av2_module("datasets.motion_forecasting.scenario_serialization")
    path, split = scenario_case
    ref = ser.load_argoverse_scenario_parquet(path)
    raw = read_scenario(path, split, CFG)
    assert raw.sequence_id == ref.scenario_id
    assert raw.city == ref.city_name
    focal = raw.track_ids[0]
    assert focal == ref.focal_track_id
    # Timestamps: the same linspace over the scenario (ns), relative and absolute.
    want_rel = (ref.timestamps_ns - ref.timestamps_ns[0]) / 1e9
    n = len(raw.frame_time_s)
    np.testing.assert_allclose(raw.frame_time_s, want_rel[:n], rtol=0, atol=1e-9)
    assert raw.start_timestamp_s == pytest.approx(ref.timestamps_ns[0] / 1e9, abs=1e-6)
    types, cats = raw.track_labels()
    by_id = {t.track_id: t for t in ref.tracks}
    assert set(raw.track_ids) == set(by_id)
    for a, tid in enumerate(raw.track_ids):
        track = by_id[tid]
        assert ObjectType(int(types[a])).name.lower() == track.object_type.value, tid
        assert TrackCategory(int(cats[a])).name == track.category.name, tid
        assert int(cats[a]) == track.category.value, tid
        rows = slice(int(raw.track_offsets[a]), int(raw.track_offsets[a + 1]))
        steps = np.array([s.timestep for s in track.object_states])
        xy = np.array([s.position for s in track.object_states], np.float64)
        order = np.argsort(steps, kind="stable")
        assert raw.frame[rows].tolist() == steps[order].tolist(), tid
        np.testing.assert_array_equal(raw.city_xy[rows], xy[order])
    assert by_id[focal].category.name == "FOCAL_TRACK"


def test_map_reader_matches_av2(scenario_case: tuple[Path, str]) -> None:
    map_api = av2_module("map.map_api")
    path, _ = scenario_case
    map_path = map_file_for(path)
    ref = map_api.ArgoverseStaticMap.from_json(map_path)
    ours = read_map(map_path, "city", centerline_points=10)
    lanes = ours.lanes
    segs = ref.vector_lane_segments
    assert lanes.lane_id.tolist() == sorted(segs)
    for i, lane_id in enumerate(lanes.lane_id.tolist()):
        seg = segs[lane_id]
        assert ours.lane_type[i] == seg.lane_type.value
        assert bool(lanes.is_intersection[i]) == seg.is_intersection
        assert (ours.left_mark[i], ours.right_mark[i]) == (
            seg.left_mark_type.value, seg.right_mark_type.value,
        )  # fmt: skip
        assert int(lanes.l_neighbor[i]) == (
            -1 if seg.left_neighbor_id is None else seg.left_neighbor_id
        )
        assert int(lanes.r_neighbor[i]) == (
            -1 if seg.right_neighbor_id is None else seg.right_neighbor_id
        )
        p0, p1 = lanes.predecessor_offsets[i : i + 2]
        s0, s1 = lanes.successor_offsets[i : i + 2]
        assert lanes.predecessors[p0:p1].tolist() == list(seg.predecessors)
        assert lanes.successors[s0:s1].tolist() == list(seg.successors)
        c0, c1 = lanes.centerline_offsets[i : i + 2]
        # av2's centerline: both boundaries resampled by 3-D arc length to 10 points, averaged.
        want = ref.get_lane_segment_centerline(lane_id)[:, :2]
        np.testing.assert_allclose(lanes.centerline_xy[c0:c1], want, rtol=0, atol=1e-6)
    crossings = list(ref.vector_pedestrian_crossings.values())
    assert len(ours.crossing_edges) == len(crossings)
    for got, pc in zip(ours.crossing_edges, crossings, strict=True):
        want = np.stack([pc.edge1.xyz[[0, -1], :2], pc.edge2.xyz[[0, -1], :2]])
        np.testing.assert_array_equal(got, want)
    areas = list(ref.vector_drivable_areas.values())
    assert len(ours.area_offsets) - 1 == len(areas)
    for k, da in enumerate(areas):
        a0, a1 = ours.area_offsets[k : k + 2]
        ring = da.xyz[:, :2]
        if len(ring) == a1 - a0 + 1:  # av2 closes an open boundary ring with its first point
            np.testing.assert_array_equal(ring[-1], ring[0])
            ring = ring[:-1]
        np.testing.assert_array_equal(ours.area_xy[a0:a1], ring)


# ----------------------------------------------------------------------------- metrics


def _reference(traj: np.ndarray, gt: np.ndarray, probs: np.ndarray) -> dict[str, np.ndarray]:
    """Per-scene AV2 metrics composed from av2's per-trajectory functions: the K most probable
    trajectories (stable), j* = the first smallest FDE among them."""
    m = av2_module("datasets.motion_forecasting.eval.metrics")
    out: dict[str, list[float]] = {k: [] for k in AV2_KEYS}
    for t, g, p in zip(traj, gt, probs, strict=True):
        order = np.argsort(-p, kind="stable")
        for k, suffix in ((6, ""), (1, "1")):
            kept = order[:k]
            fde = m.compute_fde(t[kept], g)
            j = int(np.argmin(fde))
            out[f"minFDE{suffix}"].append(float(fde[j]))
            out[f"minADE{suffix}"].append(float(m.compute_ade(t[kept], g)[j]))
            out[f"MR{suffix}"].append(float(m.compute_is_missed_prediction(t[kept], g, 2.0)[j]))
            if k == 6:
                brier = m.compute_brier_fde(t[kept], g, p[kept], normalize=True)
                out["brier-minFDE"].append(float(brier[j]))
    return {k: np.array(v) for k, v in out.items()}


def _check(traj: np.ndarray, gt: np.ndarray, probs: np.ndarray) -> None:
    got = av2_batch_metrics(traj, gt, probs)
    want = _reference(traj, gt, probs)
    assert set(got) == set(AV2_KEYS)
    for key in AV2_KEYS:
        np.testing.assert_allclose(got[key], want[key], rtol=0, atol=1e-9, err_msg=key)


@pytest.mark.parametrize("seed", range(8))
def test_metrics_match_av2_on_random_inputs(seed: int) -> None:
    rng = np.random.default_rng(seed)
    b, k = 64, int(rng.choice([1, 3, 6, 8]))
    origin = rng.uniform(-5000, 5000, (b, 1, 2))  # city-frame magnitudes
    gt = origin + np.cumsum(rng.normal(0, 1.0, (b, 60, 2)), axis=1)
    traj = gt[:, None] + rng.normal(0, rng.uniform(0.1, 4.0), (b, k, 60, 2)).cumsum(axis=2) / 8
    probs = rng.dirichlet(np.ones(k), size=b)
    _check(traj, gt, probs)


def test_metrics_match_av2_on_edge_cases() -> None:
    gt = np.zeros((1, 60, 2))
    gt[0, :, 0] = np.arange(60) * 0.5
    base = np.repeat(gt[:, None], 6, axis=1)
    cases = []
    exact = base.copy()  # every trajectory exact: all errors 0, probabilities tied
    cases.append((exact, np.full((1, 6), 1 / 6)))
    at_threshold = base.copy()
    at_threshold[0, :, -1, 1] += np.array([2.0, 2.0000001, 1.9999999, 3.0, 5.0, 2.0])
    cases.append((at_threshold, np.array([[0.3, 0.1, 0.2, 0.2, 0.1, 0.1]])))  # 2 m: not a miss
    tied_fde = base + np.array([1.0, 0.0])  # identical FDEs, different probabilities
    cases.append((tied_fde, np.array([[0.05, 0.4, 0.05, 0.3, 0.1, 0.1]])))
    certain = base + np.arange(6)[None, :, None, None] * 0.7
    cases.append((certain, np.array([[0.0, 0.0, 1.0, 0.0, 0.0, 0.0]])))
    far = base + 1e4  # every trajectory a miss
    cases.append((far, np.array([[0.5, 0.1, 0.1, 0.1, 0.1, 0.1]])))
    for traj, probs in cases:
        _check(traj, gt, probs)
