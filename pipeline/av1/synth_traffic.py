"""Vehicle routes on a synthetic city network and a vectorised car-following simulation.

Each vehicle follows a route of successor lanes (choosing LEFT / straight / RIGHT at branches,
optionally blending into a neighbour lane for a lane change). Longitudinal motion is IDM with
(i) leaders found through shared route lanes, (ii) curve speed limits anticipated ahead,
(iii) stop lines at signals (red windows) and stop signs (full stop, dwell, go), and
(iv) yielding at crossing connectors to whoever arrives first; merging connectors zip.
Parked cars, sidewalk pedestrians and briefly seen clutter are drawn without simulation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ftgn.pipeline.av1.synth_roads import CONTROL_NONE, CONTROL_SIGNAL, CONTROL_STOP, CityMap

F64 = np.ndarray
TURN_WEIGHTS = {"NONE": 3.0, "LEFT": 1.0, "RIGHT": 1.0}
_INF = math.inf


@dataclass(eq=False)
class Route:
    """A vehicle's path in its own arc-length coordinate (0 = start of its first lane)."""

    pts: F64
    cum: F64
    lanes: list[tuple[int, float, float]]
    """(lane, start, end) along the route; a lane change registers both lanes of the blend."""
    stops: list[tuple[float, int, float, float, float]] = field(default_factory=list)
    """(stop line, control kind, red from, red until, stop-sign dwell)."""
    dead_end: bool = False

    @property
    def length(self) -> float:
        return float(self.cum[-1])


@dataclass(eq=False)
class Vehicle:
    """A route plus IDM driver parameters (SI units; ``s0`` is the start on the route)."""

    route: Route
    s0: float
    v_init: float
    v_des: float
    a_max: float
    b_comf: float
    headway: float
    gap_min: float
    a_lat: float
    length: float
    stationary: bool = False


class Signals:
    """Per-scene signal timing: one axis is green until a switch, the other after all-red."""

    def __init__(self, rng: np.random.Generator) -> None:
        self._rng = rng
        self._state: dict[int, tuple[float, float, bool]] = {}

    def red_window(self, node: int, heading: float) -> tuple[float, float]:
        if node not in self._state:
            rng = self._rng
            self._state[node] = (
                rng.uniform(-3.0, 10.0),
                rng.uniform(0, math.pi),
                rng.random() < 0.5,
            )
        t_sw, axis, first = self._state[node]
        group = abs(math.cos(heading - axis)) > math.sqrt(0.5)
        if group == first:
            return t_sw, _INF
        return -_INF, t_sw + 3.0


def _blend(a: F64, b: F64) -> F64:
    w = np.linspace(0.0, 1.0, len(a))[:, None]
    w = w * w * (3 - 2 * w)
    blended: F64 = (1 - w) * a + w * b
    return blended


def build_route(
    city: CityMap,
    lane0: int,
    need: float,
    rng: np.random.Generator,
    signals: Signals,
    *,
    prefer: str | None = None,
    lane_change: float = 0.0,
) -> Route:
    """Follow successors from ``lane0`` until ``need`` metres (or a dead end) are covered.

    ``lane_change`` is the chance that the route blends into a neighbour lane once, on one of
    the first road lanes after ``lane0``; ``prefer`` picks the turn at the first branch.
    """
    parts = [city.pts[lane0]]
    marks: list[tuple[int, int, int]] = [(lane0, 0, len(parts[0]) - 1)]
    n_pts = len(parts[0])
    total = float(city.cum[lane0][-1])
    cur, dead = lane0, False
    change_at = int(rng.integers(0, 4)) if rng.random() < lane_change else -1
    while total < need and len(marks) < 30:
        options = city.succ[cur]
        if not options:
            dead = True
            break
        nxt = options[0]
        if len(options) > 1:
            pick = [o for o in options if city.turn[o] == prefer] if prefer else []
            if pick:
                nxt, prefer = pick[int(rng.integers(len(pick)))], None
            else:
                w = np.array([TURN_WEIGHTS[city.turn[o]] for o in options])
                nxt = options[int(rng.choice(len(options), p=w / w.sum()))]
        side = [k for k in (city.left[nxt], city.right[nxt]) if k >= 0]
        if change_at >= 0 and len(marks) > change_at and side and city.node[nxt] < 0:
            to = side[int(rng.integers(len(side)))]
            pts = _blend(city.pts[nxt], city.pts[to])
            marks.append((nxt, n_pts - 1, n_pts + len(pts) - 2))
            marks.append((to, n_pts - 1, n_pts + len(pts) - 2))
            cur, change_at = to, -1
        else:
            pts = city.pts[nxt]
            marks.append((nxt, n_pts - 1, n_pts + len(pts) - 2))
            cur = nxt
        parts.append(pts[1:])
        n_pts += len(pts) - 1
        total += float(city.cum[nxt][-1])
    pts = np.concatenate(parts)
    cum = np.concatenate(([0.0], np.cumsum(np.hypot(*np.diff(pts, axis=0).T))))
    lanes = [(lane, float(cum[a]), float(cum[b])) for lane, a, b in marks]
    route = Route(pts=pts, cum=cum, lanes=lanes, dead_end=dead)
    for lane, start, _ in lanes:
        node = city.node[lane]
        if node < 0 or city.node_control[node] == CONTROL_NONE:
            continue
        if city.node_control[node] == CONTROL_SIGNAL:
            lo, hi = signals.red_window(node, city.heading_in[lane])
            route.stops.append((start, CONTROL_SIGNAL, lo, hi, 0.0))
        else:
            route.stops.append((start, CONTROL_STOP, -_INF, _INF, float(rng.uniform(0.4, 1.6))))
    return route


def curve_limit(route: Route, a_lat: float, b_comf: float, v_des: float) -> F64:
    """Speed cap per route vertex: curvature limit, anticipated with comfortable braking."""
    d = np.diff(route.pts, axis=0)
    h = np.unwrap(np.arctan2(d[:, 1], d[:, 0]))
    seg = np.maximum(np.hypot(d[:, 0], d[:, 1]), 0.3)
    kappa = np.zeros(len(route.pts))
    kappa[1:-1] = np.abs(np.diff(h)) / (0.5 * (seg[1:] + seg[:-1]))
    kappa = np.maximum(kappa, np.roll(kappa, 1))
    v_curve = np.minimum(np.sqrt(a_lat / np.maximum(kappa, 1e-6)), v_des)
    # min over m' >= m of v(m')^2 + 2b(cum[m'] - cum[m]): a reversed running minimum
    reach = np.minimum.accumulate((v_curve**2 + 2 * b_comf * route.cum)[::-1])[::-1]
    limit: F64 = np.sqrt(np.maximum(reach - 2 * b_comf * route.cum, 0.0))
    return limit


def _pairs(city: CityMap, vehicles: list[Vehicle]) -> tuple[F64, F64, F64]:
    """Offsets (i, j) that map j's route coordinate into i's, valid while s_j in [lo, hi].

    Connectors leaving one lane overlap for their first metres, so they also count as shared
    there: a car must not drive through one turning off ahead. Connectors merging into one lane
    are aligned at their common end (a zip merge: whoever is projected behind follows).
    """
    div, merge = -1, -1 - city.n_lanes
    n = len(vehicles)
    off = np.full((n, n), np.nan)
    lo = np.full((n, n), np.nan)
    hi = np.full((n, n), np.nan)
    on_lane: dict[int, list[tuple[int, float, float]]] = {}
    for i, veh in enumerate(vehicles):
        for lane, a, b in veh.route.lanes:
            on_lane.setdefault(lane, []).append((i, a, b))
            if city.node[lane] >= 0:
                on_lane.setdefault(div - city.pred[lane][0], []).append((i, a, min(b, a + 6.0)))
                on_lane.setdefault(merge - city.succ[lane][0], []).append((i, b - 40.0, b))
    for users in on_lane.values():
        for i, ai, _ in users:
            for j, aj, bj in users:
                if i == j:
                    continue
                if np.isnan(off[i, j]):
                    off[i, j], lo[i, j], hi[i, j] = ai - aj, aj, bj
                else:
                    lo[i, j], hi[i, j] = min(lo[i, j], aj), max(hi[i, j], bj)
    return off, lo, hi


def _conflicts(city: CityMap, vehicles: list[Vehicle]) -> F64:
    """Rows (i, j, zone entry/exit on i, zone entry/exit on j) for routes that cross."""
    on_conn: dict[int, list[tuple[int, float]]] = {}
    for i, veh in enumerate(vehicles):
        for lane, a, _ in veh.route.lanes:
            if city.node[lane] >= 0:
                on_conn.setdefault(lane, []).append((i, a))
    rows = []
    for lane, users in on_conn.items():
        for other, in_s, out_s, in_o, out_o in city.conflicts.get(lane, ()):
            for j, aj in on_conn.get(other, ()):
                for i, ai in users:
                    if i < j:
                        rows.append((i, j, ai + in_s, ai + out_s, aj + in_o, aj + out_o))
    return np.array(rows, np.float64).reshape(-1, 6)


def simulate(
    city: CityMap,
    vehicles: list[Vehicle],
    steps: int,
    dt: float,
    warmup: int,
    rng: np.random.Generator,
) -> F64:
    """(N, steps, 2) centre positions of the vehicles for the recorded steps."""
    n = len(vehicles)
    par = {
        k: np.array([getattr(v, k) for v in vehicles], np.float64)
        for k in ("v_des", "a_max", "b_comf", "headway", "gap_min", "length")
    }
    still = np.array([v.stationary for v in vehicles])
    half = 0.5 * par["length"]
    lengths = np.array([v.route.length for v in vehicles])
    base = np.concatenate(([0.0], np.cumsum(lengths + 10.0)[:-1]))
    g_cum = np.concatenate([v.route.cum + b for v, b in zip(vehicles, base, strict=True)])
    g_cap = np.concatenate([curve_limit(v.route, v.a_lat, v.b_comf, v.v_des) for v in vehicles])
    end_obs = np.where([v.route.dead_end for v in vehicles], lengths - 2.0, _INF)
    end_obs = np.minimum(end_obs, lengths - 1.0)
    k_stops = max(1, max(len(v.route.stops) for v in vehicles)) + 1
    stops = np.full((n, k_stops, 5), [_INF, 0, -_INF, -_INF, 0.0])
    for i, veh in enumerate(vehicles):
        if veh.route.stops:
            stops[i, : len(veh.route.stops)] = veh.route.stops
    off, lo, hi = _pairs(city, vehicles)
    conf = _conflicts(city, vehicles)
    n_conf = len(conf)
    ca, cb = conf[:, 0].astype(np.int64), conf[:, 1].astype(np.int64)
    decided = np.zeros(n_conf, bool)
    waits = np.zeros(n_conf, bool)
    win, lose = ca.copy(), cb.copy()
    win_in, win_out, lose_in = conf[:, 2].copy(), conf[:, 3].copy(), conf[:, 4].copy()
    total = warmup + steps
    t_all = np.arange(total) * dt
    mood = 1.0 + rng.uniform(0.0, 0.1, n) * np.sin(
        np.outer(t_all, rng.uniform(0.5, 1.6, n)) + rng.uniform(0.0, 2 * math.pi, n)
    )
    v_want = par["v_des"] * mood
    s = np.array([veh.s0 for veh in vehicles])
    v = np.where(still, 0.0, [veh.v_init for veh in vehicles])
    ptr = np.zeros(n, np.int64)
    held = np.zeros(n, bool)
    dwell = np.zeros(n)
    rows = np.arange(n)
    a_max, headway, gap_min = par["a_max"], par["headway"], par["gap_min"]
    inv_2sab = 0.5 / np.sqrt(a_max * par["b_comf"])
    out = np.empty((n, steps))
    s_j = s + off  # start no faster than the gap to the leader allows
    gap0 = np.where(
        (s >= lo) & (s <= hi) & (s_j > s[:, None]), s_j - half - (s + half)[:, None], _INF
    )
    v = np.minimum(v, np.sqrt(6.0 * np.maximum(gap0.min(axis=1) - 2.0, 0.0)))
    refresh = True
    for step in range(total):
        t = t_all[step]
        if refresh:
            cur = stops[rows, ptr]
            line, is_sig, is_stop = (
                cur[:, 0],
                cur[:, 1] == CONTROL_SIGNAL,
                cur[:, 1] == CONTROL_STOP,
            )
            red_lo, red_hi, need = cur[:, 2], cur[:, 3], cur[:, 4]
            refresh = False
        front = s + half
        d_line = line - front
        red = (t >= red_lo) & (t < red_hi)
        held = (held | (is_sig & red & (d_line > v * v / 8.0 - 1.0))) & red
        dwell += (is_stop & (d_line < 3.0) & (v < 0.4)) * dt
        active = held | (is_stop & (dwell < need))
        obs = np.minimum(end_obs, np.where(active, line - 0.5, _INF))
        if n_conf:
            if not decided.all():
                da, db = conf[:, 2] - front[ca], conf[:, 4] - front[cb]
                blk_a = active[ca] & (line[ca] < conf[:, 2])
                blk_b = active[cb] & (line[cb] < conf[:, 4])
                eta_a = np.where(blk_a, _INF, np.maximum(da, 0.0) / np.maximum(v[ca], 0.5))
                eta_b = np.where(blk_b, _INF, np.maximum(db, 0.0) / np.maximum(v[cb], 0.5))
                new = ~decided & (da < 40) & (db < 40) & ((da > 0) | (db > 0)) & ~(blk_a & blk_b)
                if new.any():
                    b_wins = new & (eta_b < eta_a)
                    win = np.where(b_wins, cb, win)
                    lose = np.where(b_wins, ca, lose)
                    win_in = np.where(b_wins, conf[:, 4], win_in)
                    win_out = np.where(b_wins, conf[:, 5], win_out)
                    lose_in = np.where(b_wins, conf[:, 2], lose_in)
                    room = lose_in - 1.0 - front[lose]
                    waits |= new & (room >= v[lose] ** 2 / 8.0)
                    decided |= new
            blocked = active[win] & (line[win] < win_in)
            to_zone = win_in - front[win]
            wait = (
                waits
                & ~blocked
                & (s[win] - half[win] < win_out + 0.5)
                & (to_zone < 6.0 * np.maximum(v[win], 0.5))
            )
            if wait.any():
                np.minimum.at(obs, lose[wait], lose_in[wait] - 1.0)
        s_j = s + off
        valid = (s >= lo) & (s <= hi) & (s_j > s[:, None])
        gap_all = np.where(valid, s_j - half - front[:, None], _INF)
        lead = np.argmin(gap_all, axis=1)
        gap = np.maximum(gap_all[rows, lead], 0.1)
        dv = np.where(gap < _INF, v - v[lead], 0.0)
        gap_o = np.maximum(obs - front, 0.1)
        cap = np.interp(base + np.minimum(np.maximum(s, 0.0), lengths), g_cum, g_cap)
        v0 = np.maximum(np.minimum(v_want[step], cap), 0.5)
        free = np.maximum(1.0 - (v / v0) ** 4, -1.5)
        vt = v * headway
        inter_l = ((gap_min + vt + v * dv * inv_2sab) / gap) ** 2
        inter_o = ((1.0 + 0.5 * vt + v * v * inv_2sab) / gap_o) ** 2
        acc = np.minimum(np.maximum(a_max * (free - np.maximum(inter_l, inter_o)), -8.0), a_max)
        v_new = np.maximum(v + acc * dt, 0.0)
        v_new[still] = 0.0
        s = s + 0.5 * (v + v_new) * dt
        v = v_new
        passed = s + half > line + 1.0
        if passed.any():
            ptr += passed
            held &= ~passed
            dwell[passed] = 0.0
            refresh = True
        if step >= warmup:
            out[:, step - warmup] = s
    return _positions(vehicles, out, base, lengths, g_cum, rng, dt)


def visibility(rng: np.random.Generator, dist: F64, steps: int) -> F64:
    """Sensor-range and occlusion mask of one OTHERS track."""
    vis = dist < rng.uniform(45.0, 100.0)
    if rng.random() < 0.3:
        vis[: int(rng.integers(1, steps - 5))] = False
    if rng.random() < 0.25:
        vis[int(rng.integers(5, steps)) :] = False
    if rng.random() < 0.04:
        a = int(rng.integers(1, steps - 4))
        vis[a : a + int(rng.integers(1, 4))] = False
    return vis


def roadside(
    city: CityMap,
    outer: F64,
    rng: np.random.Generator,
    av: F64,
    *,
    parked: int,
    pedestrians: int,
    clutter: int,
    dt: float,
) -> list[tuple[F64, F64]]:
    """(xy, visible) of parked cars, pedestrians on the sidewalks and briefly seen clutter."""
    steps = len(av)
    t = np.arange(steps) * dt
    tracks = []
    kinds = ["parked"] * parked + ["ped"] * pedestrians
    for kind in kinds if len(outer) else []:
        lane = int(outer[int(rng.integers(len(outer)))])
        p, d = city.point_at(lane, float(rng.uniform(0.0, city.cum[lane][-1])))
        right = np.array([d[1], -d[0]])
        if kind == "parked":
            p = p + right * (0.5 * city.width[lane] + rng.uniform(0.8, 1.6))
            xy = np.broadcast_to(p, (steps, 2)) + rng.normal(0, rng.uniform(0.03, 0.12), (steps, 2))
        else:
            p = p + right * (0.5 * city.width[lane] + rng.uniform(2.0, 4.5))
            speed = rng.uniform(0.9, 1.8) if rng.random() < 0.8 else rng.uniform(0.0, 0.3)
            ang0 = math.atan2(d[1], d[0]) + (math.pi if rng.random() < 0.5 else 0.0)
            ang = ang0 + rng.normal(0, 0.08) + 0.05 * np.sin(t * rng.uniform(0.5, 2.0))
            step = np.stack([np.cos(ang), np.sin(ang)], axis=1) * speed * dt
            xy = p + np.cumsum(step, axis=0) + rng.normal(0, 0.08, (steps, 2))
        tracks.append((xy, visibility(rng, np.hypot(*(xy - av).T), steps)))
    near = city.lanes_near(av[0], 50.0)
    for _ in range(clutter if len(near) else 0):
        lane = int(near[int(rng.integers(len(near)))])
        p, d = city.point_at(lane, float(rng.uniform(0.0, city.cum[lane][-1])))
        n = int(rng.integers(1, 6))
        start = int(rng.integers(0, steps - n + 1))
        xy = p + rng.normal(0, 1.5, 2) + np.outer(t - t[start], d) * rng.uniform(0, 12)
        xy = xy + rng.normal(0, 0.1, (steps, 2))
        vis = np.zeros(steps, bool)
        vis[start : start + n] = True
        tracks.append((xy, vis))
    return tracks


def _positions(
    vehicles: list[Vehicle],
    s_hist: F64,
    base: F64,
    lengths: F64,
    g_cum: F64,
    rng: np.random.Generator,
    dt: float,
) -> F64:
    """Route coordinate → city xy, with a slowly varying lateral offset from the centerline."""
    pts = np.concatenate([v.route.pts for v in vehicles])
    tan = np.concatenate([np.gradient(v.route.pts, axis=0) for v in vehicles])
    tan /= np.maximum(np.hypot(tan[:, 0], tan[:, 1]), 1e-9)[:, None]
    g = (base[:, None] + np.clip(s_hist, 0.0, lengths[:, None])).ravel()
    x, y = np.interp(g, g_cum, pts[:, 0]), np.interp(g, g_cum, pts[:, 1])
    tx, ty = np.interp(g, g_cum, tan[:, 0]), np.interp(g, g_cum, tan[:, 1])
    n, steps = s_hist.shape
    t = np.arange(steps) * dt
    lat = rng.normal(0.0, 0.18, (n, 1)) + rng.uniform(0, 0.25, (n, 1)) * np.sin(
        t[None, :] * rng.uniform(0.3, 1.2, (n, 1)) + rng.uniform(0, 2 * math.pi, (n, 1))
    )
    norm = np.hypot(tx, ty) + 1e-9
    lat = lat.ravel()
    xy = np.stack([x + lat * ty / norm, y - lat * tx / norm], axis=-1)
    return xy.reshape(n, steps, 2)
