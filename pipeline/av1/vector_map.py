"""Argoverse 1 vector-map XML (``pruned_argoverse_<CITY>_<ID>_vector_map.xml``) → LaneTable.

Layout: ``<ArgoverseVectorMap>`` holds ``<node id x y [height]>`` elements and ``<way lane_id>``
elements whose children are ``<tag k v>`` (has_traffic_control, turn_direction, is_intersection,
l_neighbor_id, r_neighbor_id, predecessor*, successor*) and ``<nd ref>`` node references in
centerline order.

:class:`VectorMaps` is the AV1 lane loader that a :class:`~ftgn.pipeline.maps.MapStore` calls:
one map per city of one maps folder.
"""

from __future__ import annotations

import math
import re
import xml.etree.ElementTree as ET
from collections.abc import Callable, Mapping
from pathlib import Path

import numpy as np

from ftgn.errors import MapError
from ftgn.pipeline.parsed_maps import cached_table
from ftgn.pipeline.records import LaneTable, TurnDirection

MAP_FILE_PATTERN = re.compile(r"pruned_argoverse_(?P<city>[A-Z]+)_(?P<map_id>\d+)_vector_map\.xml$")
_TURN = {"NONE": TurnDirection.NONE, "LEFT": TurnDirection.LEFT, "RIGHT": TurnDirection.RIGHT}
_BOOL = {"True": 1, "False": 0, "true": 1, "false": 0}
"""Map tag value → 0/1 (stored as bool)."""


def find_map_files(maps_dir: str | Path) -> dict[str, Path]:
    """City name → vector-map file in ``maps_dir`` (by the release's file-name pattern)."""
    found: dict[str, Path] = {}
    root = Path(maps_dir)
    if not root.is_dir():
        raise MapError("map directory not found; expected a folder of vector-map XML", path=root)
    for p in sorted(root.iterdir()):
        m = MAP_FILE_PATTERN.search(p.name)
        if m:
            found[m.group("city")] = p
    return found


class VectorMaps:
    """City → vector-map file of one maps folder, read on demand (a ``LaneLoader``).

    ``locate`` (→ city → file) runs when a city's lanes or the cities are first asked for, so a
    caller may defer finding the folder until a scene needs it.
    """

    def __init__(self, locate: Callable[[], Mapping[str, Path]]) -> None:
        self._locate = locate
        self._files: dict[str, Path] | None = None

    @classmethod
    def of(cls, files: Mapping[str, str | Path]) -> VectorMaps:
        found = {city: Path(p) for city, p in files.items()}
        return cls(lambda: found)

    def files(self) -> dict[str, Path]:
        if self._files is None:
            self._files = dict(self._locate())
        return self._files

    def cities(self) -> tuple[str, ...]:
        return tuple(self.files())

    def load(self, city: str) -> LaneTable:
        files = self.files()
        if city not in files:
            raise MapError(
                f"no vector map for city {city!r} (have {sorted(files)}); expected "
                f"pruned_argoverse_{city}_<ID>_vector_map.xml in the maps folder",
                field="CITY_NAME",
            )
        return cached_table(files[city], city, read_vector_map)


def _int64(value: str) -> int:
    """``int(value)``; a ValueError also for values that a 64-bit lane id cannot hold."""
    out = int(value)
    if not -(2**63) <= out < 2**63:
        raise ValueError(value)
    return out


def _text(attrs: Mapping[str, object], key: str) -> str | None:
    """A lane's tag value as read from the XML (None when the tag is absent)."""
    value = attrs.get(key)
    return value if isinstance(value, str) else None


def _id_list(value: object) -> list[int]:
    """A lane's predecessor / successor ids (collected as a list while parsing)."""
    assert isinstance(value, list)  # set up as a list for every lane
    return value


def _optional_id(value: str | None, path: Path, lane: str, key: str) -> int:
    if value is None or value == "None":
        return -1
    try:
        return _int64(value)
    except ValueError:
        raise MapError(
            f"lane {lane}: {key}={value!r}; expected a lane id or None", path=path, field=key
        ) from None


def read_vector_map(path: str | Path, city: str) -> LaneTable:
    """Parse one city's vector map. Lanes come out sorted by lane id."""
    p = Path(path)
    try:
        root = ET.parse(p).getroot()
    except ET.ParseError as exc:
        line, col = exc.position
        raise MapError(
            f"malformed XML at line {line}, column {col} ({exc.msg}); expected a complete "
            "ArgoverseVectorMap document",
            path=p,
            row=line,
        ) from None
    except OSError as exc:
        raise MapError(f"cannot read file ({exc.strerror})", path=p) from None
    except (LookupError, ValueError) as exc:  # an unknown or unsupported declared encoding
        raise MapError(
            f"unreadable XML ({exc}); expected a UTF-8 ArgoverseVectorMap document", path=p
        ) from None
    nodes: dict[str, tuple[float, float]] = {}
    for node in root.iter("node"):
        try:
            xy = (float(node.attrib["x"]), float(node.attrib["y"]))
            if not (math.isfinite(xy[0]) and math.isfinite(xy[1])):
                raise ValueError(xy)
            nodes[node.attrib["id"]] = xy
        except (KeyError, ValueError):
            raise MapError(
                f"node {node.attrib!r}; expected attributes id, x, y with finite numeric x, y",
                path=p,
                field="node",
            ) from None
    lanes: list[tuple[int, list[tuple[float, float]], dict[str, object]]] = []
    for way in root.iter("way"):
        lane = way.attrib.get("lane_id", "")
        try:
            lane_id = _int64(lane)
        except ValueError:
            raise MapError(
                f"way lane_id={lane!r}; expected a 64-bit integer", path=p, field="lane_id"
            ) from None
        attrs: dict[str, object] = {"predecessor": [], "successor": []}
        points: list[tuple[float, float]] = []
        for child in way:
            if child.tag == "nd":
                ref = child.attrib.get("ref")
                if ref not in nodes:
                    raise MapError(
                        f"lane {lane_id} references missing node {ref!r}; expected a node id "
                        "defined in the map",
                        path=p,
                        field="nd",
                    )
                points.append(nodes[ref])
            elif child.tag == "tag":
                k, v = child.attrib.get("k"), child.attrib.get("v")
                if k in ("predecessor", "successor"):
                    _id_list(attrs[k]).append(_optional_id(v, p, lane, k))
                elif k is not None:
                    attrs[k] = v
        if len(points) < 2:
            raise MapError(
                f"lane {lane_id} has {len(points)} centerline node(s); expected at least 2",
                path=p,
                field="nd",
            )
        lanes.append((lane_id, points, attrs))
    if not lanes:
        raise MapError("no lanes (way elements); expected at least one", path=p)
    lanes.sort(key=lambda item: item[0])
    ids = np.array([lane[0] for lane in lanes], np.int64)
    if np.any(np.diff(ids) == 0):
        dup = int(ids[np.argmax(np.diff(ids) == 0)])
        raise MapError(f"lane id {dup} appears twice; expected unique lane ids", path=p)
    counts = np.array([len(lane[1]) for lane in lanes], np.int64)
    offsets = np.zeros(len(lanes) + 1, np.int32)
    np.cumsum(counts, out=offsets[1:])

    def tag(lane_id: int, attrs: dict[str, object], key: str, table: Mapping[str, int]) -> int:
        value = attrs.get(key, "NONE" if key == "turn_direction" else "False")
        if value not in table:
            raise MapError(
                f"lane {lane_id}: {key}={value!r}; expected one of {sorted(table)}",
                path=p,
                field=key,
            )
        return table[str(value)]

    def links(key: str) -> tuple[np.ndarray, np.ndarray]:
        lists = [[i for i in _id_list(lane[2][key]) if i >= 0] for lane in lanes]
        off = np.zeros(len(lists) + 1, np.int32)
        np.cumsum([len(v) for v in lists], out=off[1:])
        flat = np.array([i for v in lists for i in v], np.int64)
        return off, flat

    pred_off, preds = links("predecessor")
    succ_off, succs = links("successor")
    return LaneTable(
        city=city,
        lane_id=ids,
        centerline_offsets=offsets,
        centerline_xy=np.array([pt for lane in lanes for pt in lane[1]], np.float64),
        turn_direction=np.array([tag(i, a, "turn_direction", _TURN) for i, _, a in lanes], np.int8),
        is_intersection=np.array(
            [tag(i, a, "is_intersection", _BOOL) for i, _, a in lanes], np.bool_
        ),
        has_traffic_control=np.array(
            [tag(i, a, "has_traffic_control", _BOOL) for i, _, a in lanes], np.bool_
        ),
        l_neighbor=np.array(
            [
                _optional_id(_text(a, "l_neighbor_id"), p, str(i), "l_neighbor_id")
                for i, _, a in lanes
            ],
            np.int64,
        ),
        r_neighbor=np.array(
            [
                _optional_id(_text(a, "r_neighbor_id"), p, str(i), "r_neighbor_id")
                for i, _, a in lanes
            ],
            np.int64,
        ),
        predecessor_offsets=pred_off,
        predecessors=preds,
        successor_offsets=succ_off,
        successors=succs,
    )
