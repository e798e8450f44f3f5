"""City lane maps with a spatial index answering Argoverse's lane query.

Argoverse's ``get_lane_ids_in_xy_bbox(x, y, city, R)`` returns every lane whose *hallucinated
polygon* (the centerline widened to a 3.8 m lane) has an axis-aligned bounding box that overlaps,
with closed comparisons, the square [x-R, x+R] × [y-R, y+R]. :class:`LaneIndex` answers the same
question for many query points at once with a shapely STRtree over those boxes.

Maps are parsed once per process (:class:`MapStore`) and kept read-only: building a scene never
re-reads a map. The store knows no file format: a format hands it a :class:`LaneLoader` (its
cities, and city → :class:`LaneTable`), and the store calls it only when a scene first asks for a
city's lanes, so a loader may even find its maps lazily (``ftgn-prep inspect`` validates a file
before it looks for a map folder).
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field, replace
from typing import Protocol

import numpy as np
import shapely

from ftgn.errors import MapError
from ftgn.pipeline.config import MAX_LANE_POINTS
from ftgn.pipeline.records import F64, I64, LaneTable

LANE_WIDTH_M = 3.8
"""Width of the hallucinated lane polygon (Argoverse 1's default lane width)."""


def resample_polyline(points: F64, n: int) -> F64:
    """(P, 2) → (n, 2) points equally spaced in arc length, endpoints kept."""
    seg = np.linalg.norm(np.diff(points, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    if s[-1] <= 0:
        return np.repeat(points[:1], n, axis=0)
    target = np.linspace(0.0, s[-1], n)
    return np.stack([np.interp(target, s, points[:, 0]), np.interp(target, s, points[:, 1])], 1)


def limit_points(table: LaneTable, max_points: int) -> LaneTable:
    """Resample centerlines with more than ``max_points`` points; others stay untouched."""
    counts = np.diff(table.centerline_offsets)
    if counts.max() <= max_points:
        return table
    parts = []
    for k in range(len(table)):
        pts = table.centerline_xy[table.centerline_offsets[k] : table.centerline_offsets[k + 1]]
        parts.append(resample_polyline(pts, max_points) if pts.shape[0] > max_points else pts)
    offsets = np.zeros(len(parts) + 1, np.int32)
    np.cumsum([p.shape[0] for p in parts], out=offsets[1:])
    return replace(table, centerline_offsets=offsets, centerline_xy=np.concatenate(parts))


def hallucinated_bboxes(table: LaneTable, width_m: float = LANE_WIDTH_M) -> F64:
    """(L, 4) [xmin, ymin, xmax, ymax] of each centerline widened by ±width/2 along its normals."""
    xy = table.centerline_xy
    off = table.centerline_offsets
    lane_of_point = np.repeat(np.arange(len(table)), np.diff(off))
    # Direction at each point: forward difference, backward at a lane's last point.
    d = np.zeros_like(xy)
    d[:-1] = xy[1:] - xy[:-1]
    last = off[1:] - 1
    d[last] = xy[last] - xy[last - 1]
    norm = np.linalg.norm(d, axis=1, keepdims=True)
    normal = np.stack([-d[:, 1], d[:, 0]], 1) / np.where(norm > 0, norm, 1.0)
    half = 0.5 * width_m * normal
    pts = np.concatenate([xy + half, xy - half])
    lane = np.concatenate([lane_of_point, lane_of_point])
    lo = np.full((len(table), 2), np.inf)
    hi = np.full((len(table), 2), -np.inf)
    np.minimum.at(lo, lane, pts)
    np.maximum.at(hi, lane, pts)
    return np.concatenate([lo, hi], axis=1)


@dataclass(frozen=True, eq=False)
class LaneIndex:
    """A city's lanes plus the STRtree over their hallucinated-polygon bounding boxes."""

    table: LaneTable
    bboxes: F64
    tree: shapely.STRtree = field(repr=False)

    @classmethod
    def build(cls, table: LaneTable, max_points: int = MAX_LANE_POINTS) -> LaneIndex:
        table = limit_points(table, max_points)
        bboxes = hallucinated_bboxes(table)
        boxes = shapely.box(bboxes[:, 0], bboxes[:, 1], bboxes[:, 2], bboxes[:, 3])
        return cls(table=table, bboxes=bboxes, tree=shapely.STRtree(boxes))

    def query(self, city_xy: F64, radius_m: float) -> I64:
        """Sorted unique lane rows whose box overlaps the ±radius square around any point."""
        if city_xy.shape[0] == 0:
            return np.zeros(0, np.int64)
        x, y = city_xy[:, 0], city_xy[:, 1]
        lo_x, lo_y = x.min() - radius_m, y.min() - radius_m
        hi_x, hi_y = x.max() + radius_m, y.max() + radius_m
        # One coarse query over the points' envelope, then the exact per-point box test.
        cand: I64 = self.tree.query(shapely.box(lo_x, lo_y, hi_x, hi_y)).astype(np.int64)
        if cand.size == 0:
            return cand
        b = self.bboxes[cand]
        # Nearly every candidate overlaps some point's square, so a sample of the points
        # settles most of them and only the rest meet every point: the same test on the same
        # floats ("any point" in two parts): 64 instead of 240 us on a dense scene's 590 points.
        step = max(1, city_xy.shape[0] // _SAMPLE_POINTS)
        hit = _any_point_hits(b, city_xy[::step], radius_m)
        if not hit.all():
            rest = np.flatnonzero(~hit)
            hit[rest] = _any_point_hits(b[rest], city_xy, radius_m)
        return np.sort(cand[hit])


_SAMPLE_POINTS = 32
"""Points of a lane query's first pass (every k-th observed point)."""


def _any_point_hits(b: F64, xy: F64, radius_m: float) -> np.ndarray:
    """(C,) whether box ``b[c]`` (x_min, y_min, x_max, y_max) overlaps the ±radius square
    around any point of ``xy``."""
    x, y = xy[:, 0:1], xy[:, 1:2]
    overlaps = (
        (b[:, 0] <= x + radius_m)
        & (b[:, 2] >= x - radius_m)
        & (b[:, 1] <= y + radius_m)
        & (b[:, 3] >= y - radius_m)
    )
    return np.asarray(overlaps.any(axis=0))


class LaneLoader(Protocol):
    """What a format hands a :class:`MapStore`: the cities it has maps for, and one city's lanes."""

    def cities(self) -> tuple[str, ...]: ...

    def load(self, city: str) -> LaneTable:
        """The city's lanes; a MapError when it has no map or its map is broken."""
        ...


@dataclass(frozen=True)
class NoCityMaps:
    """The loader of a format whose inputs carry their own maps (AV2): no shared city maps."""

    def cities(self) -> tuple[str, ...]:
        return ()

    def load(self, city: str) -> LaneTable:
        raise MapError(f"no shared map for city {city!r}; this format reads each input's own map")


class MapStore(Mapping[str, LaneIndex]):
    """City → :class:`LaneIndex`, each map loaded at most once per process, on first use."""

    def __init__(self, loader: LaneLoader, max_points: int = MAX_LANE_POINTS) -> None:
        self._loader = loader
        self._max_points = max_points
        self._cache: dict[str, LaneIndex] = {}
        self._failed: dict[str, MapError] = {}
        """A broken map is loaded once: every later scene of its city gets the same error."""

    def __getitem__(self, city: str) -> LaneIndex:
        if city not in self._cache:
            if city in self._failed:
                raise self._failed[city].with_traceback(None)
            try:
                table = self._loader.load(city)
            except MapError as exc:
                self._failed[city] = exc
                raise
            self._cache[city] = LaneIndex.build(table, self._max_points)
        return self._cache[city]

    def __contains__(self, city: object) -> bool:
        return city in self._loader.cities()

    def __iter__(self) -> Iterator[str]:
        return iter(self._loader.cities())

    def __len__(self) -> int:
        return len(self._loader.cities())
