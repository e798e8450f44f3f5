"""Argoverse 2 local vector map (``log_map_archive_<id>.json``) → :class:`Av2Map` / LaneTable.

Layout: a JSON object with ``lane_segments`` ({id: segment}), ``pedestrian_crossings``
({id: {edge1, edge2}}) and ``drivable_areas`` ({id: {area_boundary}}); points are
``{"x", "y", "z"}`` in the city frame (m). A lane segment holds ``left_lane_boundary`` and
``right_lane_boundary`` polylines (both in the direction of travel), ``is_intersection``,
``lane_type``, ``predecessors``, ``successors`` and ``left_neighbor_id`` / ``right_neighbor_id``.

What becomes of it: the centerline of a lane is the mean of its two boundaries after both are
resampled to the same number of points (the pipeline's polyline length) equally spaced in 3-D arc
length, which is how ``av2``'s ``ArgoverseStaticMap.get_lane_segment_centerline`` computes it
(the conformance tests check this); then z is dropped.
AV2 maps have no turn direction and no traffic-control flag: turn_direction is NONE and
has_traffic_control False for every lane.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ftgn.errors import MapError
from ftgn.pipeline.config import MAX_LANE_POINTS
from ftgn.pipeline.records import F64, I32, LaneMark, LaneTable, LaneType, TurnDirection

MAP_FILE = re.compile(r"^log_map_archive_(?P<id>.+)\.json$")
LANE_TYPES: tuple[str, ...] = tuple(t.name for t in LaneType)
MARK_TYPES: tuple[str, ...] = tuple(m.name for m in LaneMark)
"""AV2's lane boundary mark types (``left_lane_mark_type`` / ``right_lane_mark_type``)."""


@dataclass(frozen=True, eq=False)
class Av2Map:
    """One scenario's local map: its lanes, plus the polygons FTGN does not use."""

    lanes: LaneTable
    lane_type: tuple[str, ...]
    """(L,) AV2 lane_type per lane, lane-id order."""
    left_mark: tuple[str, ...]
    """(L,) mark type of each lane's left boundary, lane-id order (UNKNOWN where absent)."""
    right_mark: tuple[str, ...]
    """(L,) mark type of each lane's right boundary."""
    crossing_edges: F64
    """(C, 2, 2, 2) float64: the two edges (2 points each, x/y) of each pedestrian crossing."""
    area_offsets: I32
    """(D + 1,) point offsets of each drivable area's boundary into ``area_xy``."""
    area_xy: F64
    """(Pd, 2) float64 drivable-area boundary points (m, city frame)."""


def map_file_for(scenario_path: str | Path) -> Path:
    """The map next to a scenario: ``log_map_archive_<id>.json``, else the folder's only one."""
    p = Path(scenario_path)
    sid = p.stem.removeprefix("scenario_")
    named = p.parent / f"log_map_archive_{sid}.json"
    if named.is_file():
        return named
    found = sorted(p.parent.glob("log_map_archive_*.json"))
    if len(found) == 1:
        return found[0]
    raise MapError(
        f"{len(found)} log_map_archive_*.json files next to the scenario; expected {named.name}",
        path=p.parent,
    )


class _Reader:
    """Field access with errors that name the element and what was expected."""

    def __init__(self, path: Path) -> None:
        self.path = path

    def fail(self, where: str, message: str, key: str | None = None) -> MapError:
        return MapError(f"{where}: {message}", path=self.path, field=key)

    def points(self, obj: dict[str, Any], key: str, where: str, *, with_z: bool = False) -> F64:
        """(P, 2) x, y of a polyline, or (P, 3) x, y, z with ``with_z`` (z 0 where absent)."""
        pts = obj.get(key)
        if not isinstance(pts, list) or len(pts) < 2:
            n = len(pts) if isinstance(pts, list) else None
            raise self.fail(where, f"{key} has {n} point(s); expected a list of >= 2 points", key)
        try:
            xy = np.array(
                [(float(q["x"]), float(q["y"])) + ((float(q.get("z", 0.0)),) if with_z else ())
                 for q in pts],
                np.float64,
            )  # fmt: skip
        except (KeyError, TypeError, ValueError):
            raise self.fail(
                where, f"{key}: expected points {{x, y, z}} with numbers", key
            ) from None
        if not np.isfinite(xy).all():
            raise self.fail(where, f"{key}: non-finite coordinate; expected finite metres", key)
        return xy

    def optional_id(self, obj: dict[str, Any], key: str, where: str) -> int:
        value = obj.get(key)
        if value is None:
            return -1
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.fail(where, f"{key}={value!r}; expected a lane id or null", key)
        return value

    def id_list(self, obj: dict[str, Any], key: str, where: str) -> list[int]:
        value = obj.get(key, [])
        if not isinstance(value, list) or not all(
            isinstance(v, int) and not isinstance(v, bool) for v in value
        ):
            raise self.fail(where, f"{key}={value!r}; expected a list of lane ids", key)
        return value

    def section(self, doc: dict[str, Any], key: str, required: bool) -> list[dict[str, Any]]:
        """The elements of a top-level section ({id: element}; a list is accepted too)."""
        value = doc.get(key)
        if value is None and not required:
            return []
        if isinstance(value, dict):
            value = list(value.values())
        if not isinstance(value, list) or not all(isinstance(v, dict) for v in value):
            raise self.fail("map", f"{key} is {type(value).__name__}; expected {{id: object}}", key)
        return value


def resample_polylines(polylines: list[F64], n: int) -> F64:
    """(M, n, D): each (P_i, D) polyline resampled to ``n`` points equally spaced in arc length
    (measured in all D coordinates), endpoints kept (``maps.resample_polyline`` for many
    polylines in one numpy pass)."""
    counts = np.array([q.shape[0] for q in polylines], np.int64)
    xy = np.concatenate(polylines)
    start = np.concatenate([[0], np.cumsum(counts)[:-1]])
    seg = np.zeros(xy.shape[0])
    seg[1:] = np.linalg.norm(np.diff(xy, axis=0), axis=1)
    seg[start] = 0.0  # no segment between consecutive polylines
    s = np.cumsum(seg)
    s -= np.repeat(s[start], counts)  # arc length within each polyline
    length = s[start + counts - 1]
    # Shift each polyline's arc lengths apart so that one np.interp serves all of them.
    gap = float(length.max()) + 1.0
    shift = np.arange(counts.shape[0]) * gap
    u = s + np.repeat(shift, counts)
    target = (np.linspace(0.0, 1.0, n)[None, :] * length[:, None] + shift[:, None]).reshape(-1)
    out = np.stack([np.interp(target, u, xy[:, d]) for d in range(xy.shape[1])], axis=1)
    return out.reshape(-1, n, xy.shape[1])


def _links(lists: list[list[int]]) -> tuple[np.ndarray, np.ndarray]:
    off = np.zeros(len(lists) + 1, np.int32)
    np.cumsum([len(v) for v in lists], out=off[1:])
    return off, np.array([i for v in lists for i in v], np.int64)


def read_map(path: str | Path, city: str, centerline_points: int = MAX_LANE_POINTS) -> Av2Map:
    """Parse one local map; lanes come out sorted by id, each centerline with
    ``centerline_points`` points."""
    p = Path(path)
    if centerline_points < 2:
        raise ValueError("centerline_points must be >= 2")
    try:
        doc = json.loads(p.read_bytes())
    except json.JSONDecodeError as exc:
        raise MapError(
            f"malformed JSON at line {exc.lineno}, column {exc.colno} ({exc.msg}); expected a "
            "complete log_map_archive document",
            path=p, row=exc.lineno,
        ) from None  # fmt: skip
    except UnicodeDecodeError:
        raise MapError("not UTF-8 text; expected a JSON document", path=p) from None
    except OSError as exc:
        raise MapError(f"cannot read file ({exc.strerror})", path=p) from None
    r = _Reader(p)
    if not isinstance(doc, dict):
        raise r.fail("map", f"top level is {type(doc).__name__}; expected a JSON object")
    segments = r.section(doc, "lane_segments", required=True)
    if not segments:
        raise r.fail("map", "no lane_segments; expected at least one", "lane_segments")
    lanes = []
    for seg in segments:
        lane_id = seg.get("id")
        if isinstance(lane_id, bool) or not isinstance(lane_id, int):
            raise r.fail("lane_segments", f"id={lane_id!r}; expected an integer", "id")
        where = f"lane {lane_id}"
        left = r.points(seg, "left_lane_boundary", where, with_z=True)
        right = r.points(seg, "right_lane_boundary", where, with_z=True)
        inter = seg.get("is_intersection", False)
        if not isinstance(inter, bool):
            raise r.fail(
                where, f"is_intersection={inter!r}; expected true or false", "is_intersection"
            )
        lane_type = seg.get("lane_type", "VEHICLE")
        if lane_type not in LANE_TYPES:
            raise r.fail(
                where, f"lane_type={lane_type!r}; expected one of {list(LANE_TYPES)}", "lane_type"
            )
        marks = []
        for key in ("left_lane_mark_type", "right_lane_mark_type"):
            mark = seg.get(key, "UNKNOWN")
            if mark not in MARK_TYPES:
                raise r.fail(where, f"{key}={mark!r}; expected one of {list(MARK_TYPES)}", key)
            marks.append(mark)
        lanes.append((
            lane_id, (left, right), inter, lane_type,
            r.optional_id(seg, "left_neighbor_id", where),
            r.optional_id(seg, "right_neighbor_id", where),
            r.id_list(seg, "predecessors", where), r.id_list(seg, "successors", where),
            marks[0], marks[1],
        ))  # fmt: skip
    lanes.sort(key=lambda lane: lane[0])
    ids = np.array([lane[0] for lane in lanes], np.int64)
    if np.any(np.diff(ids) == 0):
        dup = int(ids[np.argmax(np.diff(ids) == 0)])
        raise r.fail("lane_segments", f"lane id {dup} appears twice; expected unique ids", "id")
    n = len(lanes)
    offsets = np.arange(n + 1, dtype=np.int32) * centerline_points
    bounds = resample_polylines([b for lane in lanes for b in lane[1]], centerline_points)
    centerlines = 0.5 * (bounds[0::2, :, :2] + bounds[1::2, :, :2])  # left and right alternate
    pred_off, preds = _links([lane[6] for lane in lanes])
    succ_off, succs = _links([lane[7] for lane in lanes])
    table = LaneTable(
        city=city,
        lane_id=ids,
        centerline_offsets=offsets,
        centerline_xy=centerlines.reshape(-1, 2),
        turn_direction=np.full(n, TurnDirection.NONE, np.int8),
        is_intersection=np.array([lane[2] for lane in lanes], bool),
        has_traffic_control=np.zeros(n, bool),
        l_neighbor=np.array([lane[4] for lane in lanes], np.int64),
        r_neighbor=np.array([lane[5] for lane in lanes], np.int64),
        predecessor_offsets=pred_off,
        predecessors=preds,
        successor_offsets=succ_off,
        successors=succs,
        lane_type=np.array([LaneType[lane[3]] for lane in lanes], np.int8),
        left_mark=np.array([LaneMark[lane[8]] for lane in lanes], np.int8),
        right_mark=np.array([LaneMark[lane[9]] for lane in lanes], np.int8),
    )
    crossings = [
        np.stack([r.points(c, "edge1", f"crossing {c.get('id')}")[[0, -1]],
                  r.points(c, "edge2", f"crossing {c.get('id')}")[[0, -1]]])
        for c in r.section(doc, "pedestrian_crossings", required=False)
    ]  # fmt: skip
    areas = [
        r.points(a, "area_boundary", f"drivable area {a.get('id')}")
        for a in r.section(doc, "drivable_areas", required=False)
    ]
    area_offsets = np.zeros(len(areas) + 1, np.int32)
    np.cumsum([a.shape[0] for a in areas], out=area_offsets[1:])
    return Av2Map(
        lanes=table,
        lane_type=tuple(lane[3] for lane in lanes),
        left_mark=tuple(lane[8] for lane in lanes),
        right_mark=tuple(lane[9] for lane in lanes),
        crossing_edges=np.stack(crossings) if crossings else np.zeros((0, 2, 2, 2)),
        area_offsets=area_offsets,
        area_xy=np.concatenate(areas) if areas else np.zeros((0, 2)),
    )


def read_lane_table(
    path: str | Path, city: str, centerline_points: int = MAX_LANE_POINTS
) -> LaneTable:
    """Just the lanes of a local map (what scene building needs)."""
    return read_map(path, city, centerline_points).lanes
