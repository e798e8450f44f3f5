"""Scene pictures: PNGs are written with and without predictions and variants; the CLI finds scenes."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import typer
from typer.testing import CliRunner

from ftgn.cli.prep.inspect import inspect
from ftgn.cli.prep.render import render
from ftgn.errors import ConfigError
from ftgn.pipeline.augment import apply_augmentation
from ftgn.pipeline.cache.builder.driver import build_cache
from ftgn.pipeline.cache.read.split_reader import CacheSplit, open_cache
from ftgn.pipeline.config import AugmentConfig, CacheConfig
from ftgn.pipeline.render import augmented_points, edge_segments, render_histograms, render_scene
from ftgn.pipeline.vectors import AGENT_COL, LANE_COL, vectorize

MIN_PNG_BYTES = 20_000
"""A blank 800 × 800 figure compresses to a few kB; a drawn scene is far larger."""


@pytest.fixture(scope="module")
def built(synth_raw: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("render") / "cache"
    config = CacheConfig(scenes_per_shard=8, augment=AugmentConfig(variants=2))
    build_cache(synth_raw, synth_raw / "map_files", root, workers=1, config=config)
    return root


@pytest.fixture(scope="module")
def val(built: Path) -> CacheSplit:
    return open_cache(built, "val")


def test_png_plain(val: CacheSplit, tmp_path: Path) -> None:
    out = render_scene(val.scene(0), tmp_path / "a" / "scene.png")
    assert out == tmp_path / "a" / "scene.png"
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert out.stat().st_size > MIN_PNG_BYTES


def test_png_with_predictions_and_variant(val: CacheSplit, tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    pred = np.cumsum(rng.normal(0.0, 0.3, (6, 30, 2)) + np.array([0.0, 1.0]), axis=1)
    prob = rng.dirichlet(np.ones(6))
    out = render_scene(
        val.scene(1), tmp_path / "p.png", t=5, predictions=pred, probabilities=prob,
        augment=val.augmentation(1, 1), title="variant 1",
    )  # fmt: skip
    assert out.stat().st_size > MIN_PNG_BYTES
    assert render_scene(val.scene(1), tmp_path / "q.png", predictions=pred).stat().st_size > 0


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"t": 20}, "outside the observed frames"),
        ({"t": -1}, "outside the observed frames"),
        ({"predictions": np.zeros((6, 30))}, "(K, T, 2)"),
        ({"predictions": np.zeros((6, 30, 2)), "probabilities": np.ones(3)}, "3 probabilities"),
    ],
    ids=["t-past-obs", "t-negative", "pred-shape", "prob-count"],
)
def test_bad_arguments(
    val: CacheSplit, tmp_path: Path, kwargs: dict[str, Any], message: str
) -> None:
    with pytest.raises(ConfigError, match=message.replace("(", r"\(").replace(")", r"\)")):
        render_scene(val.scene(0), tmp_path / "x.png", **kwargs)


def test_augmented_points_match_apply_augmentation(val: CacheSplit) -> None:
    """Vectorizing the augmented points gives the start/end columns of apply_augmentation."""
    for i in range(len(val)):
        scene, params = val.scene(i), val.augmentation(i, 0)
        a_xy, l_xy, fut = augmented_points(scene, params)
        moved = dataclasses.replace(scene, agent_xy=a_xy, lane_xy=l_xy)
        ref, ref_fut = apply_augmentation(vectorize(scene), scene.future_xy, params)
        got = vectorize(moved)
        cols = [AGENT_COL[c] for c in ("start_x", "start_y", "end_x", "end_y")]
        cols += [LANE_COL[c] for c in ("start_x", "start_y", "end_x", "end_y")]
        np.testing.assert_allclose(got.values[:, cols], ref.values[:, cols], atol=1e-5)
        np.testing.assert_allclose(fut, ref_fut, atol=1e-6)


def test_edge_segments_join_the_nodes_of_each_edge(val: CacheSplit) -> None:
    scene = val.scene(0)
    for t in (0, 19):
        src, dst = scene.edges_at(t)
        segs = edge_segments(scene, scene.agent_xy, scene.lane_xy, t)
        assert segs.shape == (int((src != dst).sum()), 2, 2)
        assert np.isfinite(segs).all()
        lane = dst[src != dst] >= scene.num_agents
        # Agent–lane edges exist only under 2 m, so each segment to a lane is shorter than that.
        assert (np.linalg.norm(segs[lane, 1] - segs[lane, 0], axis=1) < 2.0).all()


def test_histograms(built: Path, tmp_path: Path) -> None:
    from ftgn.pipeline.cache.summary.stats import cache_stats

    out = render_histograms(cache_stats(built), tmp_path / "h.png")
    assert out.stat().st_size > MIN_PNG_BYTES


def app() -> typer.Typer:
    a = typer.Typer()
    a.command("render")(render)
    a.command("inspect")(inspect)
    return a


def test_cli_render_by_id_index_and_variant(built: Path, val: CacheSplit, tmp_path: Path) -> None:
    runner = CliRunner()
    train = open_cache(built, "train")
    sid = train.scene(3).scene_id  # found by id although --split is not given
    r = runner.invoke(
        app(),
        [
            "render",
            "--cache",
            str(built),
            "--scene",
            sid,
            "--out",
            str(tmp_path / "a.png"),
            "--t",
            "7",
        ],
    )
    assert r.exit_code == 0, r.output
    assert f"id {sid}" in r.output and (tmp_path / "a.png").stat().st_size > MIN_PNG_BYTES
    r = runner.invoke(
        app(),
        [
            "render",
            "--cache",
            str(built),
            "--scene",
            "1",
            "--split",
            "val",
            "--variant",
            "1",
            "--out",
            str(tmp_path / "b.png"),
        ],
    )
    assert r.exit_code == 0, r.output
    assert (tmp_path / "b.png").is_file()
    if val.scene(1).scene_id != "1":
        assert f"id {val.scene(1).scene_id}" in r.output


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--scene", "no-such-scene"], "no scene with id 'no-such-scene'"),
        (["--scene", "0", "--variant", "2"], "variant 2; this cache has 2"),
        (["--scene", "0", "--split", "nope"], "no split 'nope'"),
    ],
    ids=["unknown-id", "variant-range", "unknown-split"],
)
def test_cli_render_errors(built: Path, tmp_path: Path, args: list[str], message: str) -> None:
    r = CliRunner().invoke(
        app(), ["render", "--cache", str(built), *args, "--out", str(tmp_path / "x.png")]
    )
    assert r.exit_code != 0
    assert message in r.output
    assert not (tmp_path / "x.png").exists()


def test_cli_inspect_png(synth_raw: Path, tmp_path: Path) -> None:
    csv = sorted((synth_raw / "val" / "data").glob("*.csv"))[0]
    png = tmp_path / "inspect.png"
    r = CliRunner().invoke(app(), ["inspect", str(csv), "--png", str(png), "--t", "10"])
    assert r.exit_code == 0, r.output
    assert png.stat().st_size > MIN_PNG_BYTES


def test_framed_on_the_agent_by_default(val: CacheSplit) -> None:
    """The default frame holds the AGENT's history and future with 10 m around them, not the
    whole scene; --radius is a square around its last observed point; --whole-scene every
    agent. Edges are drawn light."""
    from ftgn.pipeline.render import EDGE_ALPHA, draw_scene

    scene = max((val.scene(i) for i in range(len(val))), key=lambda s: np.ptp(s.agent_xy, 0).max())
    agent = scene.agent_points(0)
    pts = np.concatenate([agent, scene.future_xy])

    def limits(**kw: object) -> tuple[tuple[float, float], tuple[float, float]]:
        ax = draw_scene(scene, **kw).axes[0]  # type: ignore[arg-type]
        return ax.get_xlim(), ax.get_ylim()

    (x0, x1), (y0, y1) = limits()
    assert x0 <= pts[:, 0].min() - 9.9 and x1 >= pts[:, 0].max() + 9.9
    assert y0 <= pts[:, 1].min() - 9.9 and y1 >= pts[:, 1].max() + 9.9
    (wx0, wx1), _ = limits(whole_scene=True)
    assert wx1 - wx0 > x1 - x0  # the whole scene is wider than the AGENT's frame
    assert wx0 <= scene.agent_xy[:, 0].min() and wx1 >= scene.agent_xy[:, 0].max()
    (rx0, rx1), (ry0, ry1) = limits(radius=30.0)
    assert (rx0, rx1) == pytest.approx((agent[-1, 0] - 30, agent[-1, 0] + 30))
    assert (ry0, ry1) == pytest.approx((agent[-1, 1] - 30, agent[-1, 1] + 30))
    assert EDGE_ALPHA <= 0.4
