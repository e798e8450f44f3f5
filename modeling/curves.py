"""Loss and validation curves of a run, drawn from its ``metrics.jsonl`` (``ftgn plot``).

Drawn on a bare :class:`matplotlib.figure.Figure` (Agg canvas, no pyplot state), as the renderer
does: the training losses per step (faint) with their running mean over ``SMOOTH`` steps, and
each validation's minADE/minFDE (m, left axis) and miss rate (right axis).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure
from matplotlib.ticker import NullFormatter, ScalarFormatter

from ftgn.errors import DataError
from ftgn.modeling.run.log import METRICS, read_jsonl

SMOOTH = 20
"""Steps in the running mean drawn over each training loss."""


def running_mean(values: np.ndarray, window: int) -> np.ndarray:
    """Mean of the last ``window`` values at each point (fewer at the start)."""
    sums = np.cumsum(np.concatenate([[0.0], values]))
    idx = np.arange(1, values.shape[0] + 1)
    lo = np.maximum(idx - window, 0)
    means: np.ndarray = (sums[idx] - sums[lo]) / (idx - lo)
    return means


def curves_figure(records: list[dict[str, Any]], title: str) -> Figure:
    train = [r for r in records if r.get("kind") == "train"]
    val = [r for r in records if r.get("kind") == "val"]
    fig = Figure(figsize=(12, 4.5), layout="constrained")
    ax_loss, ax_val = fig.subplots(1, 2)
    steps = np.array([r["step"] for r in train], np.float64)
    terms = sorted({k for r in train for k in r if k.startswith("loss/")})
    for i, key in enumerate(terms):
        values = np.array([r.get(key, np.nan) for r in train], np.float64)
        color = f"C{i}"
        ax_loss.plot(steps, values, color=color, alpha=0.25, linewidth=0.8)
        label = f"{key.removeprefix('loss/')} (running mean of {SMOOTH} steps)"
        ax_loss.plot(steps, running_mean(values, SMOOTH), color=color, label=label)
    ax_loss.set(xlabel="optimizer step", ylabel="training loss (per step; unitless)",
                title="training losses")  # fmt: skip
    if terms and min(float(r.get(k, 1.0)) for r in train for k in terms) > 0:
        ax_loss.set_yscale("log")
        ax_loss.yaxis.set_major_formatter(ScalarFormatter())
        ax_loss.yaxis.set_minor_formatter(NullFormatter())
    ax_loss.grid(True, alpha=0.3)
    ax_loss.legend(loc="upper right", fontsize="small")
    if val:
        vsteps = [r["step"] for r in val]
        for key, marker in (("minADE", "o"), ("minFDE", "s")):
            ax_val.plot(vsteps, [r[key] for r in val], marker=marker, label=f"{key} (m)")
        ax_val.set(xlabel="optimizer step", ylabel="displacement error (m)")
        mr = ax_val.twinx()
        mr.plot(vsteps, [r["MR"] for r in val], color="C3", marker="^", linestyle="--",
                label="MR (fraction, right axis)")  # fmt: skip
        mr.set_ylabel("miss rate (fraction of scenes, FDE > 2 m)")
        lines = ax_val.get_lines() + mr.get_lines()
        ax_val.legend(lines, [str(line.get_label()) for line in lines], loc="best",
                      fontsize="small")  # fmt: skip
        ax_val.grid(True, alpha=0.3)
        ax_val.set_title("validation (best of K modes)")
    else:
        ax_val.set_axis_off()
        ax_val.text(0.5, 0.5, "no validation in this run", ha="center", va="center")
    fig.suptitle(title)
    return fig


def plot_run(run_dir: Path, out: Path) -> Path:
    """Draw ``run_dir``'s curves into ``out`` (PNG), written atomically."""
    records = read_jsonl(run_dir / METRICS)
    if not any(r.get("kind") == "train" for r in records):
        raise DataError(f"has no training steps in {METRICS} to plot", path=run_dir)
    steps = max(int(r["step"]) for r in records if r.get("kind") == "train")
    fig = curves_figure(records, f"run {run_dir.name}: {steps} steps")
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.tmp-{os.getpid()}.png")
    fig.savefig(tmp, dpi=110)
    os.replace(tmp, out)
    return out
