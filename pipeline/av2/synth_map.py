"""Local vector maps for the synthetic Argoverse 2 generator, in the ``log_map_archive`` layout.

A scenario's map is the part of a synthetic city network (:mod:`ftgn.pipeline.av1.synth_roads`,
the AV1 generator's roads) around the scenario's tracks, written as AV2 writes its maps:

- ``lane_segments`` {id: segment}: the centerline and its ``left_lane_boundary`` /
  ``right_lane_boundary`` (the centerline shifted by half the lane width), ``lane_type``,
  ``is_intersection``, the boundaries' mark types, ``predecessors`` / ``successors`` and the
  ``left_neighbor_id`` / ``right_neighbor_id`` inside the local map;
- ``pedestrian_crossings`` {id: {edge1, edge2}}: one across the whole road before each
  intersection approach on the right-hand side of the road;
- ``drivable_areas`` {id: {area_boundary}}: the outlines of the union of the lane polygons.

Lane types: city lanes are VEHICLE; the outermost lane of some roads is a BUS lane; some roads
get a BIKE lane (1.6 m wide) right of their outermost lane, linked along the road. Mark types: the
left edge of a direction (the road's middle) DOUBLE_SOLID_YELLOW, between lanes of one direction
DASHED_WHITE, the right edge SOLID_WHITE, a bike lane's edges SOLID_WHITE, intersection
connectors NONE. Which roads get bus and bike lanes depends on the lane id only, so a city's
lanes keep their types in every scenario. Points are ``{x, y, z}`` rounded to 1 cm like the
release; z follows a gentle per-city slope.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import numpy as np
import shapely

from ftgn.pipeline.av1.synth_roads import CityMap

F64 = np.ndarray
BIKE_WIDTH_M = 1.6
BIKE_GAP_M = 0.2
BIKE_ID_OFFSET = 50_000_000
"""A bike lane's id: its road lane's id plus this (city ids stay below 10 million)."""
CROSSING_ID_OFFSET = 60_000_000
"""A crossing's id: the id of the approach lane it lies on plus this."""
AREA_ID_BASE = 70_000_000
CROSSING_WIDTH_M = 3.0
LOCAL_RADIUS_M = 80.0
"""Lanes with a point within this distance of a scenario's tracks make up its local map."""


@lru_cache(maxsize=1 << 16)
def _hash(lane_id: int, salt: int) -> float:
    """A fixed number in [0, 1) per lane id: decides bus and bike lanes, map-wide."""
    return float(np.random.default_rng([int(lane_id), salt]).random())


def _normal(pts: F64) -> F64:
    """(P, 2) unit left normals of a polyline (central differences)."""
    tan = np.gradient(pts, axis=0)
    tan /= np.maximum(np.hypot(tan[:, 0], tan[:, 1]), 1e-9)[:, None]
    return np.stack([-tan[:, 1], tan[:, 0]], axis=1)


@dataclass(frozen=True, kw_only=True)
class _Lane:
    lane_id: int
    centerline: F64
    width: float
    lane_type: str
    intersection: bool
    left_mark: str
    right_mark: str
    left: int
    right: int
    pred: list[int]
    succ: list[int]


def _has_bike(city: CityMap, k: int) -> bool:
    return city.node[k] < 0 and city.right[k] < 0 and _hash(int(city.lane_id[k]), 2) < 0.3


def _city_lane(city: CityMap, k: int) -> _Lane:
    ids = city.lane_id
    road = city.node[k] < 0
    outer = city.right[k] < 0
    bus = road and outer and city.road_lanes[k] >= 2 and _hash(int(ids[k]), 1) < 0.25
    bike = _has_bike(city, k)
    if road:
        left_mark = "DASHED_WHITE" if city.left[k] >= 0 else "DOUBLE_SOLID_YELLOW"
        right_mark = "SOLID_WHITE" if outer else "DASHED_WHITE"
    else:
        left_mark = right_mark = "NONE"
    return _Lane(
        lane_id=int(ids[k]), centerline=city.pts[k], width=city.width[k],
        lane_type="BUS" if bus else "VEHICLE", intersection=not road,
        left_mark=left_mark, right_mark=right_mark,
        left=int(ids[city.left[k]]) if city.left[k] >= 0 else -1,
        right=int(ids[k]) + BIKE_ID_OFFSET if bike else (
            int(ids[city.right[k]]) if city.right[k] >= 0 else -1),
        pred=[int(ids[p]) for p in city.pred[k]], succ=[int(ids[s]) for s in city.succ[k]],
    )  # fmt: skip


def _bike_lane(city: CityMap, k: int) -> _Lane:
    ids = city.lane_id
    shift = 0.5 * city.width[k] + BIKE_GAP_M + 0.5 * BIKE_WIDTH_M
    pts = city.pts[k] - _normal(city.pts[k]) * shift
    return _Lane(
        lane_id=int(ids[k]) + BIKE_ID_OFFSET, centerline=pts, width=BIKE_WIDTH_M,
        lane_type="BIKE", intersection=False, left_mark="SOLID_WHITE", right_mark="SOLID_WHITE",
        left=int(ids[k]), right=-1,
        pred=[int(ids[p]) + BIKE_ID_OFFSET for p in city.pred[k] if _has_bike(city, p)],
        succ=[int(ids[s]) + BIKE_ID_OFFSET for s in city.succ[k] if _has_bike(city, s)],
    )  # fmt: skip


def _points(xy: F64, slope: tuple[float, float]) -> list[dict[str, float]]:
    xyz = np.round(np.column_stack([xy, 20.0 + xy @ np.asarray(slope)]), 2).tolist()
    return [{"x": x, "y": y, "z": z} for x, y, z in xyz]


def _crossings(city: CityMap, lanes: list[int]) -> list[tuple[int, tuple[F64, F64]]]:
    """(edge1, edge2) across the road before each kept outermost approach lane's intersection."""
    approach = set(city.approach_idx.tolist())
    out = []
    for k in lanes:
        if k not in approach or city.right[k] >= 0 or city.cum[k][-1] < 2 * CROSSING_WIDTH_M:
            continue
        end, d = city.point_at(k, float(city.cum[k][-1]) - 0.5)
        n = np.array([-d[1], d[0]])
        w = city.width[k]
        a, b = end - n * (0.5 * w + 0.5), end + n * ((2 * city.road_lanes[k] - 0.5) * w + 0.5)
        back = d * CROSSING_WIDTH_M
        out.append((k, (np.stack([a, b]), np.stack([a - back, b - back]))))
    return out


def local_map(city: CityMap, around: F64, map_seed: int = 0) -> dict[str, Any]:
    """The ``log_map_archive`` document of the lanes within :data:`LOCAL_RADIUS_M` of any point
    of ``around`` ((N, 2) city-frame metres)."""
    probe = around[:: max(1, len(around) // 64)]
    near = city.lanes_near(probe.mean(axis=0), LOCAL_RADIUS_M + float(np.ptp(probe, axis=0).max()))
    kept = []
    for k in near.tolist():
        pts = city.pts[k]
        d = np.hypot(*(pts[:, None, :] - probe[None, :, :]).transpose(2, 0, 1))
        if float(d.min()) < LOCAL_RADIUS_M:
            kept.append(k)
    lanes = [_city_lane(city, k) for k in kept]
    lanes += [_bike_lane(city, k) for k in kept if _has_bike(city, k)]
    present = {lane.lane_id for lane in lanes}
    slope_rng = np.random.default_rng([map_seed, city.map_id, 7])
    slope = (float(slope_rng.normal(0, 0.01)), float(slope_rng.normal(0, 0.01)))
    segments: dict[str, Any] = {}
    polygons = []
    for lane in sorted(lanes, key=lambda q: q.lane_id):
        off = _normal(lane.centerline) * (0.5 * lane.width)
        left, right = lane.centerline + off, lane.centerline - off
        polygons.append(shapely.Polygon(np.concatenate([left, right[::-1]])))
        segments[str(lane.lane_id)] = {
            "centerline": _points(lane.centerline, slope),
            "id": lane.lane_id,
            "is_intersection": lane.intersection,
            "lane_type": lane.lane_type,
            "left_lane_boundary": _points(left, slope),
            "left_lane_mark_type": lane.left_mark,
            "left_neighbor_id": lane.left if lane.left in present else None,
            "predecessors": [p for p in lane.pred if p in present],
            "right_lane_boundary": _points(right, slope),
            "right_lane_mark_type": lane.right_mark,
            "right_neighbor_id": lane.right if lane.right in present else None,
            "successors": [s for s in lane.succ if s in present],
        }
    crossings = {}
    for k, (e1, e2) in _crossings(city, kept):
        cid = int(city.lane_id[k]) + CROSSING_ID_OFFSET
        crossings[str(cid)] = {"edge1": _points(e1, slope), "edge2": _points(e2, slope), "id": cid}
    areas: dict[str, Any] = {}
    union = shapely.union_all(shapely.buffer(np.array(polygons), 0.05)).simplify(0.1)
    parts = list(getattr(union, "geoms", [union]))
    for i, part in enumerate(sorted(parts, key=lambda g: g.bounds)):
        aid = AREA_ID_BASE + i
        ring = np.asarray(part.exterior.coords)[:-1, :2]
        areas[str(aid)] = {"area_boundary": _points(ring, slope), "id": aid}
    return {"drivable_areas": areas, "lane_segments": segments, "pedestrian_crossings": crossings}
