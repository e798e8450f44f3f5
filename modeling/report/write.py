"""Write a report folder: ``report.json``, ``index.html``, ``worst/*.png`` (the gallery, drawn
as ``ftgn render`` draws a scene: history, ground truth, the K predictions with their
probabilities, lanes) and, with ``--explore K``, ``explore/*.html`` (each of the K worst scenes
as an explorer page, linked from the gallery)."""

from __future__ import annotations

import os
import shutil
from pathlib import Path
from typing import Any

import numpy as np

from ftgn.atomic import write_json_atomic, write_text_atomic
from ftgn.errors import ConfigError
from ftgn.modeling.report.collect import ModelScenes
from ftgn.modeling.report.contents import EXPLORE_DIR
from ftgn.modeling.report.explore_predictions import write_report_pages
from ftgn.modeling.report.index_page import render_page
from ftgn.pipeline.cache.read.split_reader import CacheSplit
from ftgn.pipeline.explorer.page import DEFAULT_STEP_FRAMES
from ftgn.pipeline.records import SceneRecord
from ftgn.pipeline.render import draw_scene

REPORT_FILES = ("report.json", "index.html", "worst", EXPLORE_DIR)


def draw_failure(scene: SceneRecord, preds: np.ndarray, probs: np.ndarray, title: str,
                 out: Path) -> None:  # fmt: skip
    """``ftgn render``'s drawing of one scene, framed on the AGENT (its default)."""
    fig = draw_scene(scene, predictions=preds, probabilities=probs, title=title)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)


def check_report_dir(out: Path, *, overwrite: bool = False) -> None:
    """A report goes into a new or empty folder, or replaces a report with ``overwrite``: never
    into a folder that holds anything else."""
    if out.exists() and not out.is_dir():
        raise ConfigError(f"{out} is a file; --report wants a folder", field="report")
    if out.is_dir():
        other = sorted(p.name for p in out.iterdir() if p.name not in REPORT_FILES)
        if other and not (out / "report.json").exists():
            raise ConfigError(
                f"{out} holds other files ({', '.join(other[:3])}); give a new or empty folder, "
                "or one holding a report to replace",
                field="report",
            )
        if (out / "report.json").exists() and not overwrite:
            raise ConfigError(f"{out} holds a report already; pass --overwrite to replace it",
                              field="report")  # fmt: skip


def render_gallery(out: Path, data: dict[str, Any], model: ModelScenes, cache: CacheSplit) -> None:
    """One PNG per worst scene of ``model`` (the report's first), named as ``data`` says."""
    worst = out / "worst"
    if worst.exists():
        shutil.rmtree(worst)
    worst.mkdir(parents=True)
    for g in data["failures"]["worst"]:
        preds, probs = model.kept[g["index"]]
        title = (f"#{g['rank']} {g['scene_id']}: minFDE {g['metrics']['minFDE']:.2f} m, "
                 f"{g['failure']}")  # fmt: skip
        draw_failure(cache.scene(g["index"]), preds, probs, title, out / g["image"])


def write_report(
    out: Path, data: dict[str, Any], model: ModelScenes, cache: CacheSplit, *,
    overwrite: bool = False, step_frames: int = DEFAULT_STEP_FRAMES,
) -> Path:  # fmt: skip
    """The report folder ``out`` for ``data`` (replacing a report there with ``overwrite``);
    returns the page's path. ``step_frames``: the model's temporal-graph step, for the explorer
    pages."""
    check_report_dir(out, overwrite=overwrite)
    out.mkdir(parents=True, exist_ok=True)
    render_gallery(out, data, model, cache)
    write_report_pages(out, data, model, cache, step_frames=step_frames)
    write_json_atomic(out / "report.json", data)
    page = out / "index.html"
    write_text_atomic(page, render_page(data), tmp=out / f".index.html.tmp-{os.getpid()}")
    return page
