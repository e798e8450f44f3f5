"""Consistency of one decoded shard: shapes from the count arrays, offsets, codes, finite values.

Pure functions over the columns of :func:`~ftgn.pipeline.cache.store.shard_decode.decode_arrays`:
counts sum to the flat lengths, edge indices address existing nodes, enum codes are known and
every float is finite, so a shard that passes never fails mid-epoch. Each problem is one line
that names the shard (``label``) and the array.
"""

from __future__ import annotations

import numpy as np

from ftgn.pipeline.cache.store.shard_layout import ARRAYS, CITY_NAMES, SHARD_SCHEMA, untext

COUNT_OF_LEVEL = {
    "agent": "scene_num_agents",
    "agent_point": "agent_num_points",
    "lane": "scene_num_lanes",
    "lane_point": "lane_num_points",
    "edge": "frame_num_edges",
}
"""Level → the parent-level array whose sum is the level's row count."""


def _bad(
    label: str, name: str, mask: np.ndarray, what: str, values: np.ndarray | None = None
) -> list[str]:
    """One line for all rows of ``name`` where ``mask`` holds: how many, and the first."""
    bad = np.flatnonzero(mask)
    if bad.size == 0:
        return []
    i = int(bad[0])
    value = "" if values is None else f": {values[i]}"
    return [f"{label}: array {name!r} has {bad.size} {what} (first at row {i}{value})"]


def check_columns(
    label: str, cols: dict[str, np.ndarray], *, dims: dict[str, int], num_scenes: int,
    max_lane_points: int,
) -> list[str]:  # fmt: skip
    """Shape, offset and value problems of one decoded shard (pure; ``label`` names the shard)."""
    ids = untext(cols["scene_id"], errors="replace")
    tracks = untext(cols["agent_track_id"], errors="replace")
    out = []
    if len(ids) != num_scenes:
        out.append(
            f"{label}: array 'scene_id' lists {len(ids)} scenes; the manifest says {num_scenes}"
        )
    if len(set(ids)) != len(ids) or "" in ids:
        out.append(f"{label}: array 'scene_id' has empty or repeated ids")
    counts = {"scene": len(ids), "bytes": -1}
    for level, name in COUNT_OF_LEVEL.items():
        counts[level] = int(cols[name].astype(np.int64).sum())
    counts["node"] = counts["agent"] + counts["lane"]
    for name, spec in ARRAYS.items():
        if spec["level"] == "bytes":
            continue
        inner = tuple(d if isinstance(d, int) else dims[d] for d in spec.get("inner", []))
        want = (counts[spec["level"]], *inner)
        if cols[name].shape != want:
            out.append(
                f"{label}: array {name!r} has shape {cols[name].shape}; the {spec['level']} "
                f"counts give {want}"
            )
    if out:
        return out  # offsets are inconsistent; value checks would index out of range
    if len(tracks) != counts["agent"]:
        out.append(
            f"{label}: array 'agent_track_id' lists {len(tracks)} ids for {counts['agent']} agents"
        )
    return out + _check_values(label, cols, dims["obs_steps"], max_lane_points)


def _check_values(label: str, c: dict[str, np.ndarray], obs: int, max_lane: int) -> list[str]:
    out: list[str] = []
    n_agents = c["scene_num_agents"].astype(np.int64)
    n_lanes = c["scene_num_lanes"].astype(np.int64)
    a_start = np.concatenate([[0], np.cumsum(n_agents)])
    out += _bad(
        label, "city", ~np.isin(c["city"], list(CITY_NAMES)), "unknown city codes", c["city"]
    )
    out += _bad(label, "scene_num_agents", n_agents < 1, "scenes without an AGENT", n_agents)
    kind = c["agent_kind"]
    out += _bad(label, "agent_kind", ~np.isin(kind, [0, 1, 2]), "unknown kind codes", kind)
    for name in ("agent_object_type", "agent_category", "lane_type", "lane_left_mark",
                 "lane_right_mark"):  # fmt: skip
        codes = list(SHARD_SCHEMA["enums"][ARRAYS[name]["enum"]].values())
        out += _bad(label, name, ~np.isin(c[name], codes), "unknown codes", c[name])
    first = np.zeros(kind.shape[0], bool)
    first[a_start[:-1][n_agents > 0]] = True
    out += _bad(
        label, "agent_kind", first & (kind != 0), "scenes whose node 0 is not the AGENT", kind
    )
    npts = c["agent_num_points"].astype(np.int64)
    lpts = c["lane_num_points"].astype(np.int64)
    for name, counts, most in (
        ("agent_num_points", npts, obs),
        ("lane_num_points", lpts, max_lane),
    ):
        what = f"{name.split('_')[0]}s outside 2..{most} points"
        out += _bad(label, name, (counts < 2) | (counts > most), what, counts)
    frame = c["agent_frame"].astype(np.int64)
    out += _bad(label, "agent_frame", frame >= obs, f"frames >= obs_steps {obs}", frame)
    p_first = np.zeros(frame.shape[0], bool)
    p_first[np.cumsum(npts)[:-1]] = True
    if frame.size:
        step = np.diff(frame, prepend=-1)
        out += _bad(
            label,
            "agent_frame",
            (step <= 0) & ~p_first,
            "frames not increasing within an agent",
            frame,
        )
    for name, allowed in (("lane_turn", [-1, 0, 1]), ("lane_intersection", [-1, 1]),
                          ("lane_traffic_control", [-1, 1])):  # fmt: skip
        out += _bad(label, name, ~np.isin(c[name], allowed), f"values outside {allowed}", c[name])
    lane_scene = np.repeat(np.arange(n_lanes.shape[0]), n_lanes)
    lid = c["lane_id"]
    if lid.size > 1:
        same = lane_scene[1:] == lane_scene[:-1]
        out += _bad(label, "lane_id", np.concatenate([[False], same & (lid[1:] <= lid[:-1])]),
                    "lane ids not ascending within a scene", lid)  # fmt: skip
    out += _check_edges(label, c, n_agents, n_lanes)
    for name in ("origin_city_xy", "rotation_rad", "obs_time_s", "future_xy", "agent_xy", "lane_xy",
                 "aug_scale", "aug_offset"):  # fmt: skip
        flat = c[name].reshape(c[name].shape[0], -1)
        out += _bad(label, name, ~np.isfinite(flat).all(axis=1), "rows with NaN or inf")
    return out


def _check_edges(
    label: str, c: dict[str, np.ndarray], n_agents: np.ndarray, n_lanes: np.ndarray
) -> list[str]:
    fe = c["frame_num_edges"].astype(np.int64)
    s, t_obs = fe.shape
    scene = np.repeat(np.arange(s), fe.sum(axis=1))
    frame = np.repeat(np.tile(np.arange(t_obs), s), fe.reshape(-1))
    src, dst = c["edge_src"].astype(np.int64), c["edge_dst"].astype(np.int64)
    nodes = (n_agents + n_lanes)[scene]
    out = _bad(
        label,
        "edge_src",
        (src < 0) | (src >= n_agents[scene]),
        "sources that are not agents of their scene",
        src,
    )
    out += _bad(
        label, "edge_dst", (dst < src) | (dst >= nodes), "targets outside src..num_nodes-1", dst
    )
    if src.size > 1 and not out:
        key = ((scene * t_obs + frame) * 32768 + src) * 32768 + dst
        out += _bad(label, "edge_src", np.concatenate([[False], np.diff(key) <= 0]),
                    "edges not sorted and unique within a frame", src)  # fmt: skip
    return out
