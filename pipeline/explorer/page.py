"""One scene as a page to play in a browser: the scene record as a compact JSON payload, inlined
with the explorer's script and style (package data beside this module) into one HTML file that
needs no server and fetches nothing.

The payload keeps the record's own numbers: every float32 coordinate as its shortest decimal
(which parses back to the same float32), the edges as the record's node pairs, so the page draws
exactly what the cache holds and a test can read the drawn positions back and compare them.
Predictions, metrics, facts and slices come from the caller (``ftgn explore``, the report) as
JSON-ready blocks; this module knows nothing of the model.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
from matplotlib import colormaps
from matplotlib.colors import to_hex

from ftgn.atomic import write_file_atomic
from ftgn.errors import ConfigError
from ftgn.pipeline.records import SceneRecord
from ftgn.pipeline.render import (
    EDGE_COLOUR,
    KIND_STYLE,
    LANE_GREY,
    LANE_INTERSECTION,
    PAD_M,
)

PAYLOAD_VERSION = 1
DEFAULT_STEP_FRAMES = 2
"""Observed frames the model merges into one temporal-graph step: ``ModelConfig``'s default
``time_split_size`` (a test holds them equal; the pipeline cannot import the model's config)."""
TEMPLATE = ("explorer.html", "explorer.css", "explorer.js")
"""The page, its style and its script (package data: ``pipeline/explorer/``)."""
STYLE_MARK, SCRIPT_MARK, DATA_MARK, TITLE_MARK = (
    "/*FTGN:STYLE*/", "/*FTGN:SCRIPT*/", "<!--FTGN:DATA-->", "<!--FTGN:TITLE-->",
)  # fmt: skip
TRUTH_COLOUR = KIND_STYLE[0][1]
"""The AGENT's ground-truth future: the AGENT's colour, dashed (as ``render`` draws it)."""


def f32_list(values: npt.ArrayLike) -> list[float]:
    """Flat float32 values as the shortest decimals that parse back to the same float32 (a JSON
    number of 5-9 digits instead of the 17 of its float64 widening)."""
    flat = np.asarray(values, np.float32).reshape(-1)
    return [float(s) for s in flat.astype(str)]


def int_list(values: npt.ArrayLike) -> list[int]:
    return [int(v) for v in np.asarray(values).reshape(-1).tolist()]


def mode_colours(k: int) -> list[str]:
    """The colour of each of ``k`` predictions: ``render``'s viridis ramp."""
    return [to_hex(c) for c in colormaps["viridis"](np.linspace(0.15, 0.85, k))]


def scene_payload(
    scene: SceneRecord, *, dt_s: float, step_frames: int = DEFAULT_STEP_FRAMES,
    title: str | None = None,
) -> dict[str, Any]:  # fmt: skip
    """The record as the page reads it (scene frame, metres): agents, lanes, the AGENT's future,
    each observed frame's edges, the observed times and the step window of the temporal graph.

    ``step_frames``: the frames one temporal-graph step merges (the model's ``time_split_size``);
    the page draws the edges of the current frame and, lighter, of the other frames of its step.
    """
    if step_frames < 1:
        raise ConfigError(f"step_frames must be >= 1, got {step_frames}", field="step_frames")
    kinds = {str(int(k)): {"label": label, "colour": colour, "width": width}
             for k, (label, colour, width, _) in KIND_STYLE.items()}  # fmt: skip
    return {
        "version": PAYLOAD_VERSION,
        "title": title or f"{scene.scene_id} ({scene.city}, {scene.split})",
        "scene": {
            "id": scene.scene_id, "split": scene.split, "city": scene.city,
            "origin_city_xy": [float(v) for v in scene.origin_city_xy],
            "rotation_rad": float(scene.rotation_rad),
        },
        "time": {
            "obs_s": f32_list(scene.obs_time_s), "dt_s": float(dt_s),
            "future_steps": int(scene.future_xy.shape[0]), "step_frames": int(step_frames),
        },
        "agents": {
            "kind": int_list(scene.agent_kind), "track": list(scene.agent_track_id),
            "offsets": int_list(scene.agent_offsets), "xy": f32_list(scene.agent_xy),
            "frame": int_list(scene.agent_frame),
        },
        "lanes": {
            "offsets": int_list(scene.lane_offsets), "xy": f32_list(scene.lane_xy),
            "intersection": [int(v > 0) for v in scene.lane_intersection.tolist()],
        },
        "future": f32_list(scene.future_xy),
        "edges": {
            "offsets": int_list(scene.edge_offsets), "src": int_list(scene.edge_src),
            "dst": int_list(scene.edge_dst),
        },
        "style": {
            "kinds": kinds, "lane": LANE_GREY, "intersection": LANE_INTERSECTION,
            "edge": EDGE_COLOUR, "truth": TRUTH_COLOUR, "pad_m": PAD_M,
        },
        "facts": [], "slices": [], "prediction": None, "links": [],
    }  # fmt: skip


def prediction_block(
    model: str, trajectories: npt.ArrayLike, probabilities: npt.ArrayLike,
    metrics: Mapping[str, Mapping[str, float | None]] | None = None, rules: str = "",
) -> dict[str, Any]:  # fmt: skip
    """The payload's ``prediction``: (K, T, 2) scene-frame trajectories (float64, kept whole),
    (K,) probabilities, their colours, and ``metrics`` (row name -> metric -> value: the model's
    and the baseline's on this scene; ``rules``: whose metric rules they follow)."""
    traj = np.asarray(trajectories, np.float64)
    prob = np.asarray(probabilities, np.float64).reshape(-1)
    if traj.ndim != 3 or traj.shape[-1] != 2 or prob.shape[0] != traj.shape[0]:
        raise ConfigError(f"predictions must be (K, T, 2) with K probabilities; got "
                          f"{traj.shape} and {prob.shape}")  # fmt: skip
    return {
        "model": model, "trajectories": [t.reshape(-1).tolist() for t in traj],
        "probabilities": prob.tolist(), "colours": mode_colours(traj.shape[0]),
        "metrics": {name: {k: finite(v) for k, v in row.items()}
                    for name, row in (metrics or {}).items()},
        "rules": rules,
    }  # fmt: skip


def finite(x: float | None) -> float | None:
    """JSON has no NaN or infinity: None stands for them."""
    return None if x is None or not np.isfinite(x) else float(x)


def with_blocks(
    payload: Mapping[str, Any], *, facts: Sequence[tuple[str, str]] = (),
    slices: Sequence[tuple[str, str]] = (), prediction: Mapping[str, Any] | None = None,
    links: Sequence[tuple[str, str]] = (),
) -> dict[str, Any]:  # fmt: skip
    """``payload`` with the scene's facts and slices ((name, value) rows), a prediction block and
    links ((text, relative href) rows) shown beside the scene."""
    return {**payload, "facts": [list(f) for f in facts], "slices": [list(s) for s in slices],
            "prediction": None if prediction is None else dict(prediction),
            "links": [list(link) for link in links]}  # fmt: skip


def _template(name: str) -> str:
    return resources.files("ftgn.pipeline.explorer").joinpath(name).read_text(encoding="utf-8")


def explorer_html(payload: Mapping[str, Any]) -> str:
    """The whole page: the template with its style, script and ``payload`` inlined. The JSON
    sits in a ``<script type="application/json">`` with every ``<`` escaped, so no value (a
    scene id, a model name) can end the element early."""
    page, style, script = (_template(n) for n in TEMPLATE)
    data = json.dumps(payload, separators=(",", ":"), allow_nan=False).replace("<", "\\u003c")
    title = str(payload["title"]).replace("&", "&amp;").replace("<", "&lt;")
    for mark, text in ((STYLE_MARK, style), (SCRIPT_MARK, script), (TITLE_MARK, title)):
        page = page.replace(mark, text, 1)
    head, sep, tail = page.partition(DATA_MARK)  # last: the data may hold any text
    if not sep:
        raise RuntimeError("the explorer template has no data mark")
    return head + data + tail


def write_explorer(out: str | Path, payload: Mapping[str, Any]) -> Path:
    """Write :func:`explorer_html` of ``payload`` to ``out`` (atomically); returns the path."""
    path = Path(out)
    if path.is_dir():
        raise ConfigError("is a folder; expected the .html file to write", path=path)
    path.parent.mkdir(parents=True, exist_ok=True)
    html = explorer_html(payload).encode("utf-8")

    def write(tmp: Path) -> None:
        tmp.write_bytes(html)

    return write_file_atomic(path, write)
