"""Scene explorer benchmarks: the page of a profile's densest val scene, its size and how fast
headless Chromium draws it; and the README's screenshot.

Usage: ``python -m bench.explore_bench [--scenes N] [--profile demo|dense]`` (or ``python -m
bench.run --only explore``); ``python -m bench.explore_bench --screenshot docs/explorer.png``
makes the README's picture (a demo-profile cache, a model trained a few hundred steps on CPU, one
val scene part-way through its future). The val split is built once under
``.bench/explore-cache-<raw>-<splits>`` and reused. Chromium is Debian's (``shutil.which("chromium")``)
driven by Playwright; without either, the browser rows say so.
"""

from __future__ import annotations

import argparse
import io
import os
import shutil
import statistics
import time
from pathlib import Path
from typing import Any

from bench.pipeline_bench import Row, ensure_data
from ftgn.pipeline.cache.read.split_reader import open_cache

PAGE_TARGET_BYTES = 1_000_000
FIRST_DRAW_TARGET_MS = 1000.0
LOADS = 5
STEPS = 50
SCREENSHOT_MAX_BYTES = 150_000
SHOT_RECIPE: dict[str, dict[str, Any]] = {"model": {"tg_residual": True, "hidden": 32},
               "train": {"lr": 0.002, "batch_size": 16, "max_steps": 300, "threads": 2, "seed": 0}}  # fmt: skip
"""The screenshot's model: small enough to train on a laptop's CPU in a few minutes."""


def ensure_val_cache(raw: Path, work: Path, splits: tuple[str, ...] = ("val",)) -> Path:
    """A cache of ``splits`` of ``raw`` (built once, then reused)."""
    root = work / f"explore-cache-{raw.name}-{'-'.join(splits)}"
    if not (root / "LATEST").is_file():
        from ftgn.pipeline.cache.builder.driver import build_cache
        from ftgn.pipeline.config import CacheConfig

        build_cache(raw, raw / "map_files", root, splits=list(splits), workers=2,
                    config=CacheConfig())  # fmt: skip
    return root


def densest(root: Path, split: str = "val") -> tuple[int, dict[str, Any]]:
    """(scene index, index row) of the scene with the most temporal edges."""
    from ftgn.pipeline.cache.index.columns import scenes_of
    from ftgn.pipeline.cache.index.scene_index import scene_index

    rows = scenes_of(scene_index(root), split)
    i = int(rows["num_edges"].arg_max() or 0)
    return i, rows.row(i, named=True)


def prep_page(root: Path, i: int, out: Path, split: str = "val") -> float:
    """``ftgn-prep explore``'s page of scene ``i``; returns the seconds the payload and the HTML
    took (the cache open and the scene read left out)."""
    from ftgn.modeling.report.scene_facts import scene_rows
    from ftgn.pipeline.cache.index.scene_index import index_table
    from ftgn.pipeline.explorer.page import scene_payload, with_blocks, write_explorer

    data = open_cache(root, split)
    scene = data.scene(i)
    table = index_table(data.store, data.manifest)
    t0 = time.perf_counter()
    facts, slices = scene_rows(scene, i, table, data.config.scene.frame_period_s)
    payload = scene_payload(scene, dt_s=data.config.scene.frame_period_s)
    write_explorer(out, with_blocks(payload, facts=facts, slices=slices))
    return time.perf_counter() - t0


def chromium() -> tuple[Any, str]:
    """(playwright's sync_playwright, Chromium's path), or (None, why there is none)."""
    path = shutil.which("chromium") or shutil.which("chromium-browser")
    if path is None:
        return None, "Chromium is not installed (apt-get install chromium)"
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        return None, "playwright is not installed (pip install -e '.[dev]')"
    return sync_playwright, path


def browser_times(page_path: Path) -> dict[str, list[float]]:
    """First draw (ms from navigation start, as the page records it) over :data:`LOADS` loads,
    the wall time from ``goto`` to the page's ready mark, and :data:`STEPS` step redraws."""
    sync_playwright, exe = chromium()
    out: dict[str, list[float]] = {"first": [], "ready": [], "step": []}
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=exe)
        for _ in range(LOADS):
            page = browser.new_page(viewport={"width": 1280, "height": 800})
            t0 = time.perf_counter()
            page.goto(page_path.resolve().as_uri())
            page.wait_for_function("document.documentElement.dataset.ready === '1'")
            out["ready"].append(1e3 * (time.perf_counter() - t0))
            out["first"].append(float(page.evaluate("window.ftgnExplorer.firstDrawMs")))
            out["step"].append(float(page.evaluate(
                f"(() => {{ const e = window.ftgnExplorer, n = e.steps(), t0 = performance.now();"
                f" for (let i = 0; i < {STEPS}; i++) e.setStep(i % n);"
                f" return (performance.now() - t0) / {STEPS}; }})()"
            )))  # fmt: skip
            page.close()
        browser.close()
    return out


def _spread(values: list[float], unit: str) -> str:
    return f"{statistics.median(values):.0f} {unit} (range {min(values):.0f}–{max(values):.0f})"


def bench_explore(raw: Path, work: Path) -> list[Row]:
    """Rows: the densest val scene's page size, its build time, and its first draw and step
    redraw in headless Chromium."""
    root = ensure_val_cache(raw, work)
    i, row = densest(root)
    page = work / f"explore-{raw.name}.html"
    build_s = min(prep_page(root, i, page) for _ in range(3))
    kb = page.stat().st_size / 1e3
    what = (f"scene {row['scene_id']}: {row['num_agents']} agents, {row['num_lanes']} lanes, "
            f"{row['num_edges']} edges")  # fmt: skip
    rows: list[Row] = [
        ("explorer page of the densest val scene", f"{kb:,.0f} kB",
         f"{what}; target < {PAGE_TARGET_BYTES / 1e6:.0f} MB"),
        ("its payload and HTML, in Python", f"{1e3 * build_s:.0f} ms", "best of 3; the scene read left out"),
    ]  # fmt: skip
    launcher, why = chromium()
    if launcher is None:
        return [*rows, ("first draw in headless Chromium", "—", f"skipped: {why}")]
    t = browser_times(page)
    rows += [
        ("first draw in headless Chromium", _spread(t["first"], "ms"),
         f"navigation start to the first frame drawn, {LOADS} loads; target < {FIRST_DRAW_TARGET_MS:.0f} ms"),
        ("page ready, as a test sees it", _spread(t["ready"], "ms"), "goto to the page's ready mark"),
        ("one step redrawn (slider moved)", f"{statistics.median(t['step']):.1f} ms",
         f"median over {LOADS} loads of the mean of {STEPS} steps"),
    ]  # fmt: skip
    return rows


# ----------------------------------------------------------------------------- screenshot


def train_shot_model(root: Path, run: Path) -> Path:
    """:data:`SHOT_RECIPE` on ``root``'s train split (once; a finished run is reused)."""
    from ftgn.modeling.checkpoints import load_checkpoint

    last = run / "last.pt"
    if last.is_file() and load_checkpoint(last)["step"] >= SHOT_RECIPE["train"]["max_steps"]:
        return last
    from ftgn.modeling.model import ModelConfig
    from ftgn.modeling.train import TrainConfig, train

    train(cache_root=root, split="train", val_split=None, run_dir=run, overwrite=True,
          model_config=ModelConfig(**SHOT_RECIPE["model"]),
          train_config=TrainConfig(num_workers=0, **SHOT_RECIPE["train"]))  # fmt: skip
    return last


def pick_scene(root: Path) -> int:
    """A val scene worth a picture: the AGENT turns and moves fast enough to spread the modes."""
    from ftgn.pipeline.cache.index.columns import scenes_of
    from ftgn.pipeline.cache.index.scene_index import scene_index

    rows = scenes_of(scene_index(root), "val").with_row_index("i")
    turning = rows.filter(rows["agent_turns"] & (rows["agent_speed_mps"] > 6.0))
    pool = turning if turning.height else rows
    return int(pool.sort("num_agents", descending=True)["i"][0])


def screenshot(out: Path, work: Path, scenes: int = 400) -> Path:
    """The README's picture: a demo-profile val scene with a trained model's predictions, part
    of the way into its future, as headless Chromium draws it (a PNG under 150 kB)."""
    from PIL import Image

    from ftgn.modeling.checkpoints import load_checkpoint, model_from_checkpoint
    from ftgn.modeling.evaluate import metric_set_of
    from ftgn.modeling.report.explore_predictions import model_page

    raw = ensure_data(work, scenes, profile="demo")
    root = ensure_val_cache(raw, work, ("train", "val"))
    ckpt = train_shot_model(root, work / f"explore-run-{raw.name}")
    model = model_from_checkpoint(load_checkpoint(ckpt)).eval()
    data = open_cache(root, "val")
    i = pick_scene(root)
    page, _ = model_page(model, "FTGN (300 CPU steps)", data, i, work / "explore-shot.html",
                         rules=metric_set_of(data))  # fmt: skip
    sync_playwright, exe = chromium()
    if sync_playwright is None:
        raise SystemExit(exe)
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=exe)
        tab = browser.new_page(viewport={"width": 1280, "height": 760})
        tab.goto(page.resolve().as_uri())
        tab.wait_for_function("document.documentElement.dataset.ready === '1'")
        tab.evaluate(f"window.ftgnExplorer.setStep({data.scene(i).obs_time_s.shape[0] + 9})")
        png = tab.screenshot()
        browser.close()
    image = Image.open(io.BytesIO(png)).convert("RGB")
    buf = io.BytesIO()
    image.save(buf, "PNG", optimize=True)
    if buf.tell() > SCREENSHOT_MAX_BYTES:  # a palette of 256 colours, then
        buf = io.BytesIO()
        image.quantize(colors=256, method=Image.Quantize.MEDIANCUT).save(buf, "PNG", optimize=True)
    if buf.tell() > SCREENSHOT_MAX_BYTES:
        raise SystemExit(f"screenshot is {buf.tell()} bytes, over {SCREENSHOT_MAX_BYTES}")
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_bytes(buf.getvalue())
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--scenes", type=int, default=2000)
    parser.add_argument("--profile", default="dense")
    parser.add_argument("--work", type=Path, default=Path(".bench"))
    parser.add_argument("--screenshot", type=Path, default=None,
                        help="write the README's screenshot here instead")  # fmt: skip
    parser.add_argument("--screenshot-scenes", type=int, default=400,
                        help="demo scenes the screenshot's model is trained on")  # fmt: skip
    args = parser.parse_args()
    args.work.mkdir(exist_ok=True)
    os.environ.setdefault("FTGN_MAP_CACHE", str((args.work / "map-cache").resolve()))
    if args.screenshot is not None:
        path = screenshot(args.screenshot, args.work, args.screenshot_scenes)
        print(f"wrote {path} ({path.stat().st_size / 1e3:.0f} kB)")
        return
    raw = ensure_data(args.work, args.scenes, profile=args.profile)
    for row in bench_explore(raw, args.work):
        print(" | ".join(row))


if __name__ == "__main__":
    main()
