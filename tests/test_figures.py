"""The pictures say what they draw: read back from the matplotlib Figure, not from the PNG."""

from __future__ import annotations

from pathlib import Path
from typing import Any, cast

import numpy as np
import pytest
from matplotlib.colors import to_hex
from matplotlib.figure import Figure
from matplotlib.legend import Legend
from matplotlib.lines import Line2D

from ftgn.pipeline.cache.builder.driver import build_cache
from ftgn.pipeline.cache.read.split_reader import CacheSplit, open_cache
from ftgn.pipeline.cache.summary.stats import cache_stats
from ftgn.pipeline.config import CacheConfig
from ftgn.pipeline.records import AgentKind
from ftgn.pipeline.render import draw_histograms, draw_scene


@pytest.fixture(scope="module")
def built(synth_raw: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("figures") / "cache"
    build_cache(synth_raw, synth_raw / "map_files", root, workers=1,
                config=CacheConfig(scenes_per_shard=8))  # fmt: skip
    return root


@pytest.fixture(scope="module")
def val(built: Path) -> CacheSplit:
    return open_cache(built, "val")


def _hex(colours: Any) -> set[str]:
    """Opaque colours as hex, alpha dropped; fully transparent ones (``facecolors='none'``) out."""
    rgba: np.ndarray = (
        np.atleast_2d(np.asarray(colours, dtype=float)) if len(colours) else np.zeros((0, 4))
    )
    return {to_hex(c[:3]) for c in rgba if c.shape[0] < 4 or c[3] > 0}


def _legend(fig: Figure) -> dict[str, set[str]]:
    """Legend label → the colours its handle shows (line, marker face and edge)."""
    legend = cast(Legend, fig.axes[0].get_legend())  # the figures draw one
    out: dict[str, set[str]] = {}
    for handle, text in zip(legend.legend_handles, legend.get_texts(), strict=True):
        assert isinstance(handle, Line2D)
        shown = set()
        if handle.get_linestyle() not in ("None", ""):
            shown.add(to_hex(handle.get_color()))
        for c in (handle.get_markerfacecolor(), handle.get_markeredgecolor()):
            if handle.get_marker() not in ("None", "", None) and not (
                isinstance(c, str) and c == "none"
            ):
                shown.add(to_hex(c))
        out[text.get_text()] = shown
    return out


def _drawn(fig: Figure) -> set[str]:
    """Every colour the scene's axes draw: lines and markers, lane and edge collections, rings."""
    ax = fig.axes[0]
    colours: set[str] = set()
    for line in ax.lines:
        colours.add(to_hex(line.get_color()))
    for coll in ax.collections:
        colours |= _hex(coll.get_edgecolor()) | _hex(coll.get_facecolor())
    return colours


def test_every_colour_drawn_is_in_the_legend_and_one_per_agent_kind(val: CacheSplit) -> None:
    i = next(i for i in range(len(val))
             if int((val.scene(i).agent_kind == AgentKind.OTHERS).sum()) >= 3)  # fmt: skip
    scene = val.scene(i)
    rng = np.random.default_rng(0)
    pred = np.cumsum(rng.normal(0.0, 0.3, (6, 30, 2)) + np.array([0.0, 1.0]), axis=1)
    fig = draw_scene(scene, predictions=pred, probabilities=rng.dirichlet(np.ones(6)))
    legend = _legend(fig)
    # Each agent kind is drawn in exactly the one colour its legend entry shows.
    labels = {"AGENT": "AGENT history", "AV": "AV", "OTHERS": "OTHERS"}
    for kind, label in labels.items():
        lines = [ln for ln in fig.axes[0].lines if ln.get_gid() == f"agent:{kind}"]
        expected = int((scene.agent_kind == AgentKind[kind]).sum())
        assert len(lines) == 2 * expected  # its track and its last point
        assert {to_hex(ln.get_color()) for ln in lines} == legend[label], kind
    # And no colour of the picture goes unexplained.
    explained = set().union(*legend.values())
    assert _drawn(fig) <= explained, _drawn(fig) - explained


def test_histogram_panels_name_their_quantity_unit_and_splits(built: Path) -> None:
    stats = cache_stats(built)
    fig = draw_histograms(stats)
    panels = [ax for ax in fig.axes if ax.get_title()]
    titles = [ax.get_title() for ax in panels]
    assert len(panels) == 6 and len(set(titles)) == 6, titles
    for word, ax in zip(("Agents", "Lanes", "Vectors", "edges", "speed", "displacement"),
                        panels, strict=True):  # fmt: skip
        assert word in ax.get_title(), ax.get_title()
        assert ax.get_xlabel() and ax.get_ylabel() == "scenes"
    assert "(m/s)" in panels[4].get_xlabel() and "(m)" in panels[5].get_xlabel()
    for ax, per_split in zip(panels, ("agents", "lanes", "vectors", "edges"), strict=False):
        legend = [t.get_text() for t in cast(Legend, ax.get_legend()).get_texts()]
        assert [t.split(":")[0] for t in legend] == list(stats["splits"]), legend
        for text, split in zip(legend, stats["splits"], strict=True):
            d = stats["splits"][split]["per_scene"][per_split]
            assert text == f"{split}: {d['count']} scenes, median {d['median']:.1f}"
    # The test split has no future: the displacement panel names only the splits that have one.
    disp = [t.get_text().split(":")[0] for t in cast(Legend, panels[5].get_legend()).get_texts()]
    assert disp == [
        s for s in stats["splits"] if stats["splits"][s]["future_displacement_m"]["count"]
    ]
    assert "test" not in disp
