"""Argoverse 2 local map reader on the real sample (``av2_sample.py``): lanes against the
released centerlines, batched resampling, and a table of bad maps."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
import shapely
from av2_sample import SCENARIO_ID, sample_dir

from ftgn.errors import MapError
from ftgn.pipeline.av2.map import map_file_for, read_map, resample_polylines
from ftgn.pipeline.maps import resample_polyline
from ftgn.pipeline.records import TurnDirection


@pytest.fixture(scope="session")
def av2_dir(shared_data: Path) -> Path:
    return sample_dir(shared_data)


@pytest.fixture(scope="session")
def map_json(av2_dir: Path) -> Path:
    return av2_dir / f"log_map_archive_{SCENARIO_ID}.json"


# ----------------------------------------------------------------------------- map


def test_map_reader(map_json: Path) -> None:
    doc = json.loads(map_json.read_text())
    m = read_map(map_json, "austin", 10)
    t = m.lanes
    segs = doc["lane_segments"]
    assert len(t) == len(segs) == 71 and np.all(np.diff(t.lane_id) > 0)
    assert np.array_equal(np.diff(t.centerline_offsets), np.full(71, 10))
    assert (t.turn_direction == TurnDirection.NONE).all() and not t.has_traffic_control.any()
    for k, lane_id in enumerate(t.lane_id.tolist()):
        seg = segs[str(lane_id)]
        assert t.is_intersection[k] == seg["is_intersection"]
        assert m.lane_type[k] == seg["lane_type"]
        assert t.l_neighbor[k] == (seg["left_neighbor_id"] or -1)
        assert t.r_neighbor[k] == (seg["right_neighbor_id"] or -1)
        preds = t.predecessors[t.predecessor_offsets[k] : t.predecessor_offsets[k + 1]]
        succs = t.successors[t.successor_offsets[k] : t.successor_offsets[k + 1]]
        assert preds.tolist() == seg["predecessors"] and succs.tolist() == seg["successors"]
        # Our centerline (mean of the resampled boundaries) lies on the released one.
        released = shapely.LineString([(p["x"], p["y"]) for p in seg["centerline"]])
        ours = t.centerline_xy[t.centerline_offsets[k] : t.centerline_offsets[k + 1]]
        assert shapely.distance(released, shapely.points(ours)).max() < 0.25, lane_id
        left = np.array([(p["x"], p["y"]) for p in seg["left_lane_boundary"]])
        right = np.array([(p["x"], p["y"]) for p in seg["right_lane_boundary"]])
        assert np.allclose(ours[0], (left[0] + right[0]) / 2)
        assert np.allclose(ours[-1], (left[-1] + right[-1]) / 2)
    assert m.crossing_edges.shape == (6, 2, 2, 2)
    assert m.area_offsets.shape == (3,) and m.area_xy.shape[0] == m.area_offsets[-1]
    assert map_file_for(map_json.parent / f"scenario_{SCENARIO_ID}.parquet") == map_json


@pytest.mark.parametrize(
    "polylines",
    [
        [np.array([[0.0, 0.0], [10.0, 0.0]])],
        [
            np.array([[0.0, 0.0], [3.0, 4.0], [3.0, 4.0], [3.0, 10.0]]),
            np.array([[1e4, -1e4], [1e4, -1e4]]),
        ],
        [
            np.cumsum(np.random.default_rng(k).normal(0, 3, (2 + k, 2)), 0) + 1e3 * k
            for k in range(30)
        ],
    ],
    ids=["segment", "repeated-and-zero-length", "random"],
)
def test_batched_resampling_equals_per_polyline(polylines: list[np.ndarray]) -> None:
    got = resample_polylines(polylines, 10)
    want = np.stack([resample_polyline(q, 10) for q in polylines])
    assert got.shape == (len(polylines), 10, 2) and np.abs(got - want).max() < 1e-9


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda text: text[: len(text) // 2], "malformed JSON at line"),
        (lambda text: json.dumps({"drivable_areas": {}}), "lane_segments is NoneType"),
        (lambda text: json.dumps({"lane_segments": {}}), "no lane_segments"),
        (lambda text: _edit_lane(text, "left_lane_boundary", [{"x": 0.0, "y": 0.0, "z": 0.0}]),
         "left_lane_boundary has 1 point(s)"),
        (lambda text: _edit_lane(text, "is_intersection", "yes"), "is_intersection='yes'"),
        (lambda text: _edit_lane(text, "left_neighbor_id", "x"), "left_neighbor_id='x'"),
    ],
    ids=["truncated", "no-lanes-key", "no-lanes", "short-boundary", "bool", "neighbour"],
)  # fmt: skip
def test_bad_maps_raise_map_errors(
    map_json: Path, tmp_path: Path, edit: Callable[[str], str], message: str
) -> None:
    path = tmp_path / map_json.name
    path.write_text(edit(map_json.read_text()))
    with pytest.raises(MapError) as info:
        read_map(path, "austin")
    assert message in str(info.value) and str(path) in str(info.value)


def _edit_lane(text: str, key: str, value: object) -> str:
    doc = json.loads(text)
    first = next(iter(doc["lane_segments"].values()))
    first[key] = value
    return json.dumps(doc)
