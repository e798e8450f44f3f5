"""Pictures of one scene (lanes, agents, future, temporal edges, predictions) and of cache stats.

Drawn on a bare :class:`matplotlib.figure.Figure` (Agg canvas): no pyplot state, no GUI backend,
safe in worker processes. Everything is in the scene frame (AGENT at the origin heading +y).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from matplotlib import colormaps
from matplotlib.axes import Axes
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from ftgn.errors import ConfigError
from ftgn.pipeline.augment import AugmentParams
from ftgn.pipeline.records import F32, AgentKind, SceneRecord

LANE_GREY = "#9a9a9a"
LANE_INTERSECTION = "#d9a441"
AGENT_RED = "#d62728"
AV_BLUE = "#1f77b4"
OTHERS_GREEN = "#2ca02c"
"""Every OTHERS track: one colour per kind, so that the legend's one entry is true of them all."""
EDGE_COLOUR = "#7b3294"
OBSERVED_RING = "black"
"""The ring around each agent observed at the frame whose edges are drawn."""
KIND_STYLE: dict[int, tuple[str, str, float, int]] = {
    AgentKind.AGENT: ("AGENT", AGENT_RED, 2.0, 5),
    AgentKind.AV: ("AV", AV_BLUE, 1.6, 4),
    AgentKind.OTHERS: ("OTHERS", OTHERS_GREEN, 1.0, 3),
}
"""Agent kind → (legend label, colour, line width, z order). Each agent line's ``gid`` is
``agent:<label>``, so a test can read back which kind an artist draws."""
PAD_M = 10.0
"""Metres drawn around what a drawing is framed on."""
EDGE_WIDTH, EDGE_ALPHA = 0.4, 0.35
"""The temporal edges, drawn light under the tracks."""


def augmented_points(
    scene: SceneRecord, params: AugmentParams, min_vectors: int = 3
) -> tuple[F32, F32, F32]:
    """(agent_xy, lane_xy, future_xy) with a variant applied as :func:`apply_augmentation` does.

    Polylines with at least ``min_vectors`` vectors are scaled by ``s`` and shifted by their
    offset; shorter ones stay untouched; the future is scaled only.
    """
    counts = np.concatenate([np.diff(scene.agent_offsets), np.diff(scene.lane_offsets)])
    if params.offsets.shape != (counts.shape[0], 2):
        raise ConfigError(
            f"augmentation offsets {params.offsets.shape}; the scene has {counts.shape[0]} nodes"
        )
    node = np.repeat(np.arange(counts.shape[0]), counts)
    xy = np.concatenate([scene.agent_xy, scene.lane_xy]).astype(np.float32)
    eligible = (counts - 1 >= min_vectors)[node]
    s = np.float32(params.scale)
    xy[eligible] = xy[eligible] * s + params.offsets[node[eligible]]
    pa = scene.agent_xy.shape[0]
    return xy[:pa], xy[pa:], (scene.future_xy * s).astype(np.float32)


def agent_positions_at(scene: SceneRecord, agent_xy: F32, t: int) -> np.ndarray:
    """(A, 2) position of each agent at observed frame ``t``; NaN where it is not observed."""
    agent = np.repeat(np.arange(scene.num_agents), np.diff(scene.agent_offsets))
    out = np.full((scene.num_agents, 2), np.nan, np.float32)
    at = scene.agent_frame == t
    out[agent[at]] = agent_xy[at]
    return out


def edge_segments(scene: SceneRecord, agent_xy: F32, lane_xy: F32, t: int) -> np.ndarray:
    """(E', 2, 2) segments of frame ``t``'s edges (self-loops left out): agent to agent, and
    agent to the lane's waypoint closest to the agent."""
    src, dst = (e.astype(np.int64) for e in scene.edges_at(t))
    pos = agent_positions_at(scene, agent_xy, t)
    a = scene.num_agents
    segs = []
    for i, j in zip(src.tolist(), dst.tolist(), strict=True):
        if i == j:
            continue
        p = pos[i]
        if j < a:
            q = pos[j]
        else:
            lo, hi = scene.lane_offsets[j - a], scene.lane_offsets[j - a + 1]
            pts = lane_xy[lo:hi]
            q = pts[np.argmin(((pts - p) ** 2).sum(axis=1))]
        segs.append((p, q))
    return np.asarray(segs, np.float32).reshape(-1, 2, 2)


def _draw_lanes(ax: Axes, scene: SceneRecord, lane_xy: F32) -> None:
    lines = [
        lane_xy[scene.lane_offsets[k] : scene.lane_offsets[k + 1]] for k in range(scene.num_lanes)
    ]
    inter = scene.lane_intersection > 0
    colours = np.where(inter, LANE_INTERSECTION, LANE_GREY)
    ax.add_collection(LineCollection(lines, colors=list(colours), linewidths=0.8, zorder=1))
    if scene.num_lanes:
        # One direction hint per lane: an arrow along its middle segment.
        mid = scene.lane_offsets[:-1] + (np.diff(scene.lane_offsets) - 1) // 2
        d = lane_xy[mid + 1] - lane_xy[mid]
        d = d / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-6) * 1.5
        ax.quiver(
            lane_xy[mid, 0], lane_xy[mid, 1], d[:, 0], d[:, 1], color=list(colours), angles="xy",
            scale_units="xy", scale=1, width=0.002, headwidth=5, zorder=1,
        )  # fmt: skip


def _draw_agents(ax: Axes, scene: SceneRecord, agent_xy: F32, t: int) -> None:
    for k in range(scene.num_agents):
        pts = agent_xy[scene.agent_offsets[k] : scene.agent_offsets[k + 1]]
        label, colour, width, z = KIND_STYLE[int(scene.agent_kind[k])]
        ax.plot(pts[:, 0], pts[:, 1], color=colour, linewidth=width, zorder=z, gid=f"agent:{label}")
        ax.plot(pts[-1, 0], pts[-1, 1], "o", color=colour, markersize=3 + width, zorder=z,
                gid=f"agent:{label}")  # fmt: skip
    pos = agent_positions_at(scene, agent_xy, t)
    seen = ~np.isnan(pos[:, 0])
    ax.scatter(pos[seen, 0], pos[seen, 1], s=40, facecolors="none", edgecolors=OBSERVED_RING,
               linewidths=0.8, zorder=6, gid="observed")  # fmt: skip


def _check_predictions(predictions: Any, probabilities: Any) -> tuple[np.ndarray, np.ndarray]:
    pred = np.asarray(predictions, np.float32)
    if pred.ndim != 3 or pred.shape[-1] != 2:
        raise ConfigError(f"predictions must be (K, T, 2); got {pred.shape}")
    if probabilities is None:
        prob = np.full(pred.shape[0], 1.0 / pred.shape[0], np.float32)
    else:
        prob = np.asarray(probabilities, np.float32).reshape(-1)
        if prob.shape[0] != pred.shape[0]:
            raise ConfigError(f"{prob.shape[0]} probabilities for {pred.shape[0]} predictions")
    return pred, prob


def draw_scene(
    scene: SceneRecord,
    *,
    t: int | None = None,
    predictions: np.ndarray | None = None,
    probabilities: np.ndarray | None = None,
    augment: AugmentParams | None = None,
    augment_min_vectors: int = 3,
    title: str | None = None,
    radius: float | None = None,
    whole_scene: bool = False,
) -> Figure:
    """One scene as a :class:`~matplotlib.figure.Figure` (see :func:`render_scene`); every colour
    drawn has its legend entry. Framed on the AGENT (its history, future and predictions, with
    :data:`PAD_M` around), or a square of ``radius`` m around its last observed point, or with
    ``whole_scene`` on every agent."""
    t_obs = int(scene.obs_time_s.shape[0])
    t = t_obs - 1 if t is None else t
    if not 0 <= t < t_obs:
        raise ConfigError(f"frame t={t} outside the observed frames 0..{t_obs - 1}", field="t")
    if augment is None:
        agent_xy, lane_xy, future_xy = scene.agent_xy, scene.lane_xy, scene.future_xy
    else:
        agent_xy, lane_xy, future_xy = augmented_points(scene, augment, augment_min_vectors)
    fig = Figure(figsize=(8, 8), dpi=100)
    ax = fig.add_subplot()
    _draw_lanes(ax, scene, lane_xy)
    segs = edge_segments(scene, agent_xy, lane_xy, t)
    # light: on a dense real scene the AGENT's edge star would hide its track otherwise
    ax.add_collection(
        LineCollection(list(segs), colors=EDGE_COLOUR, linewidths=EDGE_WIDTH, alpha=EDGE_ALPHA,
                       zorder=2)
    )  # fmt: skip
    _draw_agents(ax, scene, agent_xy, t)
    kinds = {int(k) for k in scene.agent_kind.tolist()}
    handles = [
        Line2D([], [], color=colour, lw=width, marker="o", markersize=3 + width,
               label="AGENT history" if kind == AgentKind.AGENT else label)
        for kind, (label, colour, width, _) in KIND_STYLE.items()
        if kind in kinds
    ]  # fmt: skip
    handles += [
        Line2D([], [], color=LANE_GREY, lw=0.8, label="lane"),
        Line2D([], [], color=LANE_INTERSECTION, lw=0.8, label="intersection lane"),
        Line2D(
            [], [], color=EDGE_COLOUR, lw=0.6, label=f"edges at t={t} ({scene.edges_at(t)[0].size})"
        ),
        Line2D([], [], ls="", marker="o", markersize=6, markerfacecolor="none",
               markeredgecolor=OBSERVED_RING, label=f"observed at t={t}"),
    ]  # fmt: skip
    agent = agent_xy[scene.agent_offsets[0] : scene.agent_offsets[1]]
    extent = [agent_xy if whole_scene else agent]
    if future_xy.shape[0]:
        ax.plot(future_xy[:, 0], future_xy[:, 1], "--", color=AGENT_RED, lw=1.6, zorder=5)
        handles.append(Line2D([], [], color=AGENT_RED, ls="--", lw=1.6, label="AGENT future"))
        extent.append(future_xy)
    if predictions is not None:
        pred, prob = _check_predictions(predictions, probabilities)
        colours = colormaps["viridis"](np.linspace(0.15, 0.85, pred.shape[0]))
        for k in np.argsort(-prob, kind="stable"):
            colour = colours[k]
            ax.plot(pred[k, :, 0], pred[k, :, 1], color=colour, lw=1.2, alpha=0.9, zorder=7)
            ax.plot(pred[k, -1, 0], pred[k, -1, 1], "*", color=colour, markersize=8, zorder=7)
            handles.append(Line2D([], [], color=colour, lw=1.2, label=f"pred {k}: p={prob[k]:.2f}"))
        extent.append(pred.reshape(-1, 2))
    pts = np.concatenate(extent)
    lo, hi = np.nanmin(pts, axis=0), np.nanmax(pts, axis=0)
    centre, half = (lo + hi) / 2, float((hi - lo).max()) / 2 + PAD_M
    if radius is not None and not whole_scene:
        centre, half = agent[-1].astype(np.float64), float(radius)
    ax.set_xlim(centre[0] - half, centre[0] + half)
    ax.set_ylim(centre[1] - half, centre[1] + half)
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel("x (m, scene frame)")
    ax.set_ylabel("y (m, scene frame)")
    variant = "" if augment is None else f", variant s={augment.scale:.2f}"
    ax.set_title(title or f"{scene.scene_id} ({scene.city}, {scene.split}{variant})")
    ax.legend(handles=handles, loc="upper left", fontsize=7, framealpha=0.8)
    return fig


def render_scene(
    scene: SceneRecord,
    out_png: str | Path,
    *,
    t: int | None = None,
    predictions: np.ndarray | None = None,
    probabilities: np.ndarray | None = None,
    augment: AugmentParams | None = None,
    augment_min_vectors: int = 3,
    title: str | None = None,
    radius: float | None = None,
    whole_scene: bool = False,
) -> Path:
    """Draw one scene to a PNG.

    ``predictions``: (K, T, 2) scene-frame trajectories and ``probabilities`` (K,) for the legend;
    ``augment``: a cached variant, drawn as the augmented geometry; ``t``: the observed frame
    whose temporal edges are drawn (default: the last observed frame).
    """
    fig = draw_scene(
        scene, t=t, predictions=predictions, probabilities=probabilities, augment=augment,
        augment_min_vectors=augment_min_vectors, title=title, radius=radius,
        whole_scene=whole_scene,
    )  # fmt: skip
    return _save(fig, out_png)


def _save(fig: Figure, out_png: str | Path) -> Path:
    out = Path(out_png)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    return out


HIST_PANELS: tuple[tuple[str | None, str, str, str], ...] = (
    ("per_scene", "agents", "Agents per scene", "agents (tracks with >= 2 observed points)"),
    ("per_scene", "lanes", "Lanes per scene", "lanes (centerlines within the query square)"),
    ("per_scene", "vectors", "Vectors per scene", "vectors (agent and lane segments)"),
    ("per_scene", "edges", "Temporal edges per scene", "edges (summed over the observed frames)"),
    (None, "agent_speed_mps", "AGENT speed at the last observed frame", "speed (m/s)"),
    (None, "future_displacement_m", "AGENT displacement over the future", "displacement (m)"),
)
"""(group in the stats, key, panel title: the quantity, x label: what is counted or its unit)."""


def draw_histograms(stats: dict[str, Any]) -> Figure:
    """One panel per distribution of :func:`ftgn.pipeline.cache.summary.stats.cache_stats`,
    titled with its quantity and labelled with its unit, a line per split named in the legend."""
    fig = Figure(figsize=(13, 7), dpi=100, layout="constrained")
    axes = fig.subplots(2, 3).reshape(-1)
    for ax, (group, key, title, xlabel) in zip(axes, HIST_PANELS, strict=True):
        for j, (split, s) in enumerate(stats["splits"].items()):
            d = (s[group] if group else s).get(key, {})
            if d.get("count"):
                line = f"{split}: {d['count']} scenes, median {d['median']:.1f}"
                ax.stairs(d["hist"]["counts"], d["hist"]["edges"], color=f"C{j}", label=line)
        ax.set_title(title, fontsize=10)
        ax.set_xlabel(xlabel, fontsize=9)
        ax.set_ylabel("scenes")
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7, title="split", title_fontsize=7)
        else:
            ax.text(0.5, 0.5, "no scene has this quantity", ha="center", va="center",
                    transform=ax.transAxes, fontsize=8, color="grey")  # fmt: skip
    fig.suptitle(f"cache {stats.get('version', '')}")
    return fig


def render_histograms(stats: dict[str, Any], out_png: str | Path) -> Path:
    """:func:`draw_histograms` to a PNG."""
    return _save(draw_histograms(stats), out_png)
