"""Procedural city road networks for the synthetic Argoverse 1 generator.

A city is a jittered grid of intersections joined by gently curved two-way roads of 1–3 lanes per
direction. Roads are cut into short lane segments (as in AV1's vector maps) whose cuts are shared
by all lanes of one direction, so left/right neighbours line up point for point (lane changes
blend two neighbours). Intersections get connector lanes (straight / LEFT / RIGHT) plus a table
of crossing conflicts between connectors, used by the traffic simulation to yield.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field, replace

import numpy as np

from ftgn.pipeline.config import AV1_CITY_MAP_IDS

F64 = np.ndarray

CONTROL_NONE, CONTROL_SIGNAL, CONTROL_STOP = 0, 1, 2


@dataclass(frozen=True, kw_only=True)
class CityStyle:
    """Per-city layout knobs: MIA is a regular, slightly rotated grid; PIT is hillier/irregular."""

    name: str
    map_id: int
    origin: tuple[float, float]
    rows: int
    cols: int
    spacing: tuple[float, float]
    rotation_deg: float
    node_jitter_m: float
    bend: float
    """Std of a road's mid-point bulge as a fraction of its length."""
    drop_edges: float
    lane_probs: tuple[float, float, float]
    """Probability of 1, 2, 3 lanes per direction."""
    controlled: float
    lane_id_base: int
    segment_m: tuple[float, float] = (24.0, 36.0)
    """Range of a road lane segment's length (m)."""


# fmt: off
CITY_STYLES: dict[str, CityStyle] = {
    "MIA": CityStyle(name="MIA", map_id=AV1_CITY_MAP_IDS["MIA"], origin=(420.0, 380.0),
                     rows=8, cols=8, spacing=(150.0, 260.0), rotation_deg=4.0, node_jitter_m=10.0,
                     bend=0.03, drop_edges=0.08, lane_probs=(0.10, 0.55, 0.35), controlled=0.65,
                     lane_id_base=9_600_000),
    "PIT": CityStyle(name="PIT", map_id=AV1_CITY_MAP_IDS["PIT"], origin=(900.0, 1450.0),
                     rows=7, cols=8, spacing=(140.0, 280.0), rotation_deg=-17.0,
                     node_jitter_m=22.0, bend=0.07, drop_edges=0.15, lane_probs=(0.20, 0.55, 0.25),
                     controlled=0.55, lane_id_base=2_100_000),
}
# fmt: on

DENSE_STYLES: dict[str, CityStyle] = {
    name: replace(style, rows=style.rows + 5, cols=style.cols + 5, segment_m=(15.0, 23.0))
    for name, style in CITY_STYLES.items()
}
"""The dense profile's cities: a bigger grid of roads cut into shorter segments (over 10,000 lane
segments a city; about 1.5× the lanes near a scene)."""
STYLES = {"demo": CITY_STYLES, "dense": DENSE_STYLES}
"""City styles by synth profile."""


@dataclass(eq=False)
class CityMap:
    """Lanes by dense index ``0..L-1``; ``lane_id`` maps them to the XML ids."""

    name: str
    map_id: int
    pts: list[F64] = field(default_factory=list)
    cum: list[F64] = field(default_factory=list)
    succ: list[list[int]] = field(default_factory=list)
    pred: list[list[int]] = field(default_factory=list)
    left: list[int] = field(default_factory=list)
    right: list[int] = field(default_factory=list)
    turn: list[str] = field(default_factory=list)
    node: list[int] = field(default_factory=list)
    """Intersection of a connector lane, -1 for road lanes."""
    heading_in: list[float] = field(default_factory=list)
    """Connector: heading (rad) of the approach it leaves; signal phases group by axis."""
    road_lanes: list[int] = field(default_factory=list)
    width: list[float] = field(default_factory=list)
    node_control: list[int] = field(default_factory=list)
    conflicts: dict[int, list[tuple[int, float, float, float, float]]] = field(default_factory=dict)
    """Connector → [(other, entry on self, exit on self, entry on other, exit on other)]."""
    lane_id: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    centroid: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    road_lane_idx: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    approach_idx: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    """Road lanes whose successors are connectors (last segment before an intersection)."""

    @property
    def n_lanes(self) -> int:
        return len(self.pts)

    def add_lane(
        self,
        pts: F64,
        *,
        node: int = -1,
        turn: str = "NONE",
        heading_in: float = 0.0,
        road_lanes: int = 1,
        width: float = 3.6,
    ) -> int:
        seg = np.hypot(*np.diff(pts, axis=0).T)
        self.pts.append(pts)
        self.cum.append(np.concatenate(([0.0], np.cumsum(seg))))
        self.succ.append([])
        self.pred.append([])
        self.left.append(-1)
        self.right.append(-1)
        self.turn.append(turn)
        self.node.append(node)
        self.heading_in.append(heading_in)
        self.road_lanes.append(road_lanes)
        self.width.append(width)
        return len(self.pts) - 1

    def link(self, a: int, b: int) -> None:
        self.succ[a].append(b)
        self.pred[b].append(a)

    def neighbours(self, left: int, right: int) -> None:
        """``left`` is the left neighbour of ``right`` (and vice versa)."""
        self.right[left] = right
        self.left[right] = left

    def point_at(self, lane: int, s: float) -> tuple[F64, F64]:
        """Point and unit tangent at arc position ``s`` of a lane."""
        pts, cum = self.pts[lane], self.cum[lane]
        i = min(max(int(np.searchsorted(cum, s)) - 1, 0), len(pts) - 2)
        d = pts[i + 1] - pts[i]
        seg = max(float(cum[i + 1] - cum[i]), 1e-9)
        return pts[i] + d * ((s - cum[i]) / seg), d / seg

    def lanes_near(self, xy: F64, radius: float) -> np.ndarray:
        """Lanes whose centroid lies in the square of half side ``radius`` around ``xy``."""
        d = np.abs(self.centroid - xy).max(axis=1)
        return np.nonzero(d < radius)[0]


def _unit(v: F64) -> F64:
    unit: F64 = v / np.maximum(np.hypot(v[..., 0], v[..., 1])[..., None], 1e-9)
    return unit


def _dense_curve(p0: F64, p1: F64, bulge: float, n: int = 160) -> tuple[F64, F64, F64]:
    """Quadratic Bézier road axis: points, arc length, unit tangents."""
    mid = 0.5 * (p0 + p1)
    d = p1 - p0
    ctrl = mid + bulge * np.array([-d[1], d[0]])
    t = np.linspace(0.0, 1.0, n)[:, None]
    pts = (1 - t) ** 2 * p0 + 2 * (1 - t) * t * ctrl + t**2 * p1
    tan = _unit(2 * (1 - t) * (ctrl - p0) + 2 * t * (p1 - ctrl))
    cum = np.concatenate(([0.0], np.cumsum(np.hypot(*np.diff(pts, axis=0).T))))
    return pts, cum, tan


def _sample(pts: F64, cum: F64, tan: F64, s: F64) -> tuple[F64, F64]:
    p = np.stack([np.interp(s, cum, pts[:, 0]), np.interp(s, cum, pts[:, 1])], axis=1)
    t = _unit(np.stack([np.interp(s, cum, tan[:, 0]), np.interp(s, cum, tan[:, 1])], axis=1))
    return p, t


def _n_points(length: float, step: float) -> int:
    return int(np.clip(round(length / step) + 1, 2, 10))


@dataclass
class _Arm:
    """One road end at an intersection: lanes arriving (innermost first) and leaving."""

    incoming: list[int]
    outgoing: list[int]
    heading_in: float
    heading_out: float


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


def _heading(v: F64) -> float:
    return math.atan2(float(v[1]), float(v[0]))


def _bezier_connector(p0: F64, h0: F64, p1: F64, h1: F64) -> F64:
    """Cubic Bézier tangent to both lanes; 0.39 × chord handles approximate a quarter circle."""
    chord = float(np.hypot(*(p1 - p0)))
    d = 0.39 * chord
    c0, c1 = p0 + h0 * d, p1 - h1 * d
    approx = chord * 1.1
    n = int(np.clip(round(approx / 2.4) + 1, 3, 10))
    t = np.linspace(0.0, 1.0, n)[:, None]
    curve: F64 = (1 - t) ** 3 * p0 + 3 * (1 - t) ** 2 * t * c0 + 3 * (1 - t) * t**2 * c1 + t**3 * p1
    return curve


def _road(
    city: CityMap,
    arms: list[dict[int, _Arm]],
    edge: int,
    i: int,
    j: int,
    pi: F64,
    pj: F64,
    radius: tuple[float, float],
    n: int,
    rng: np.random.Generator,
    style: CityStyle,
) -> None:
    """Both directions of the road i–j, cut into short aligned segments."""
    pts, cum, tan = _dense_curve(pi, pj, float(rng.normal(0.0, style.bend)))
    width = float(rng.uniform(3.3, 3.8))
    median = 0.0 if n == 1 else float(rng.uniform(0.0, 2.0))
    length = float(cum[-1])
    for forward in (True, False):
        if forward:
            p, c, t, r0, r1, a, b = pts, cum, tan, radius[0], radius[1], i, j
        else:
            p, c, t, r0, r1, a, b = pts[::-1], length - cum[::-1], -tan[::-1], *radius[::-1], j, i
        usable = length - r0 - r1
        n_seg = max(1, round(usable / rng.uniform(*style.segment_m)))
        cuts = np.linspace(r0, length - r1, n_seg + 1)
        cuts[1:-1] += rng.uniform(-0.15, 0.15, n_seg - 1) * usable / n_seg
        prev: list[int] = []
        for s_a, s_b in itertools.pairwise(cuts):
            s = np.linspace(s_a, s_b, _n_points(s_b - s_a, 3.2))
            base, tg = _sample(p, c, t, s)
            normal = np.stack([tg[:, 1], -tg[:, 0]], axis=1)
            row = []
            for k in range(n):
                off = 0.5 * median + (k + 0.5) * width
                lane = city.add_lane(np.round(base + normal * off, 3), road_lanes=n, width=width)
                row.append(lane)
                if prev:
                    city.link(prev[k], lane)
                if k:
                    city.neighbours(row[k - 1], lane)
            if not prev:
                first = row
                h_out = _heading(tg[0])
            prev = row
        arm_a = arms[a].setdefault(edge, _Arm([], [], 0.0, 0.0))
        arm_a.outgoing, arm_a.heading_out = first, h_out
        arm_b = arms[b].setdefault(edge, _Arm([], [], 0.0, 0.0))
        arm_b.incoming, arm_b.heading_in = prev, _heading(tg[-1])


def _connect(city: CityMap, node: int, arms: list[_Arm]) -> list[tuple[int, int]]:
    """Connector lanes of one intersection; returns (connector, approach index) pairs."""
    made: list[tuple[int, int]] = []

    def connector(a: int, k: int, arm_b: _Arm, kb: int, turn: str) -> int:
        src, dst = arms[a].incoming[k], arm_b.outgoing[kb]
        ps, pd = city.pts[src], city.pts[dst]
        h0, h1 = _unit(ps[-1] - ps[-2]), _unit(pd[1] - pd[0])
        lane = city.add_lane(
            np.round(_bezier_connector(ps[-1], h0, pd[0], h1), 3),
            node=node,
            turn=turn,
            heading_in=arms[a].heading_in,
            road_lanes=len(arms[a].incoming),
            width=city.width[src],
        )
        city.link(src, lane)
        city.link(lane, dst)
        made.append((lane, a))
        return lane

    for a, arm in enumerate(arms):
        n_in = len(arm.incoming)
        kinds: dict[str, list[_Arm]] = {"NONE": [], "LEFT": [], "RIGHT": []}
        for j, other in enumerate(arms):
            if j == a:
                continue
            turn = _wrap(other.heading_out - arm.heading_in)
            if abs(turn) < math.radians(40):
                kinds["NONE"].append(other)
            elif abs(turn) < math.radians(150):
                kinds["LEFT" if turn > 0 else "RIGHT"].append(other)
        groups: list[tuple[_Arm, str, list[tuple[int, int]]]] = []
        if kinds["NONE"]:
            straight = kinds["NONE"][0]
            n_out = len(straight.outgoing)
            groups.append((straight, "NONE", [(k, min(k, n_out - 1)) for k in range(n_in)]))
            groups += [(b, "LEFT", [(0, 0)]) for b in kinds["LEFT"]]
            groups += [(b, "RIGHT", [(n_in - 1, len(b.outgoing) - 1)]) for b in kinds["RIGHT"]]
        else:
            n_left = math.ceil(n_in / 2) if kinds["RIGHT"] else n_in
            if not kinds["LEFT"]:
                n_left = 0
            for b in kinds["LEFT"]:
                pairs = [(k, min(k, len(b.outgoing) - 1)) for k in range(max(n_left, 1))]
                groups.append((b, "LEFT", pairs))
            for b in kinds["RIGHT"]:
                n_out = len(b.outgoing)
                ks = range(min(n_left, n_in - 1), n_in)
                groups.append((b, "RIGHT", [(k, max(0, n_out - n_in + k)) for k in ks]))
        for b, turn_kind, pairs in groups:
            row: list[tuple[int, int]] = []
            for k, kb in pairs:
                row.append((kb, connector(a, k, b, kb, turn_kind)))
            for (kb0, c0), (kb1, c1) in itertools.pairwise(row):
                if kb1 == kb0 + 1:
                    city.neighbours(c0, c1)
    return made


def _dense(pts: F64, cum: F64, step: float = 0.5) -> tuple[F64, F64]:
    s = np.linspace(0.0, cum[-1], max(2, int(cum[-1] / step) + 1))
    return np.stack([np.interp(s, cum, pts[:, 0]), np.interp(s, cum, pts[:, 1])], axis=1), s


def _zone(city: CityMap, c1: int, c2: int, clearance: float = 2.8) -> tuple[float, ...] | None:
    """Where two connectors come closer than a car width: (entry, exit) on each, or None."""
    p, sp = _dense(city.pts[c1], city.cum[c1])
    q, sq = _dense(city.pts[c2], city.cum[c2])
    close = np.hypot(*(p[:, None] - q[None]).transpose(2, 0, 1)) < clearance
    on_p, on_q = np.nonzero(close.any(axis=1))[0], np.nonzero(close.any(axis=0))[0]
    if not len(on_p):
        return None
    return float(sp[on_p[0]]), float(sp[on_p[-1]]), float(sq[on_q[0]]), float(sq[on_q[-1]])


def _conflicts(city: CityMap, made: list[tuple[int, int]]) -> None:
    """Record crossing zones between connectors of different approaches of one intersection."""
    for x, (c1, a1) in enumerate(made):
        for c2, a2 in made[x + 1 :]:
            if a1 == a2 or city.succ[c1][0] == city.succ[c2][0]:
                continue  # diverging or merging: followed as leaders, not yielded to
            zone = _zone(city, c1, c2)
            if zone is not None:
                in1, out1, in2, out2 = zone
                city.conflicts.setdefault(c1, []).append((c2, in1, out1, in2, out2))
                city.conflicts.setdefault(c2, []).append((c1, in2, out2, in1, out1))


def build_city(name: str, map_seed: int = 0, profile: str = "demo") -> CityMap:
    """The deterministic road network of one city (independent of the scene seed)."""
    style = STYLES[profile][name]
    rng = np.random.default_rng([map_seed, style.map_id])
    rows, cols = style.rows, style.cols
    xs = np.concatenate(([0.0], np.cumsum(rng.uniform(*style.spacing, cols - 1))))
    ys = np.concatenate(([0.0], np.cumsum(rng.uniform(*style.spacing, rows - 1))))
    grid = np.stack(np.meshgrid(xs, ys), axis=-1).reshape(-1, 2)
    grid += rng.normal(0.0, style.node_jitter_m, grid.shape)
    th = math.radians(style.rotation_deg)
    rot = np.array([[math.cos(th), -math.sin(th)], [math.sin(th), math.cos(th)]])
    nodes = grid @ rot.T + np.array(style.origin)
    edges = [(r * cols + c, r * cols + c + 1) for r in range(rows) for c in range(cols - 1)]
    edges += [(r * cols + c, (r + 1) * cols + c) for r in range(rows - 1) for c in range(cols)]
    degree = np.zeros(len(nodes), int)
    for i, j in edges:
        degree[i] += 1
        degree[j] += 1
    kept = []
    for e in rng.permutation(len(edges)):
        i, j = edges[e]
        if rng.random() < style.drop_edges and degree[i] > 2 and degree[j] > 2:
            degree[i] -= 1
            degree[j] -= 1
        else:
            kept.append(edges[e])
    kept.sort()
    n_lanes = {e: int(rng.choice(3, p=style.lane_probs)) + 1 for e in kept}
    widest = np.zeros(len(nodes))
    for (i, j), n in n_lanes.items():
        widest[i] = max(widest[i], n)
        widest[j] = max(widest[j], n)
    radius = widest * 3.6 + rng.uniform(4.0, 7.0, len(nodes))
    city = CityMap(name=name, map_id=style.map_id)
    node_arms: list[dict[int, _Arm]] = [{} for _ in nodes]
    for e, (i, j) in enumerate(kept):
        _road(
            city,
            node_arms,
            e,
            i,
            j,
            nodes[i],
            nodes[j],
            (radius[i], radius[j]),
            n_lanes[(i, j)],
            rng,
            style,
        )
    approach: set[int] = set()
    for v, by_edge in enumerate(node_arms):
        arms = list(by_edge.values())
        ctrl = CONTROL_NONE
        if len(arms) >= 3 and rng.random() < style.controlled:
            ctrl = CONTROL_SIGNAL if rng.random() < 0.7 else CONTROL_STOP
        city.node_control.append(ctrl)
        made = _connect(city, v, arms)
        _conflicts(city, made)
        for arm in arms:
            approach.update(arm.incoming)
    n = city.n_lanes
    city.lane_id = style.lane_id_base + rng.choice(400_000, size=n, replace=False).astype(np.int64)
    city.centroid = np.array([p.mean(axis=0) for p in city.pts])
    city.road_lane_idx = np.array([k for k in range(n) if city.node[k] < 0], np.int64)
    city.approach_idx = np.array(sorted(approach), np.int64)
    return city
