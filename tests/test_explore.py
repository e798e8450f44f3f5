"""The scene explorer (issue #33): ``ftgn-prep explore``, ``ftgn explore`` and ``ftgn eval
--report DIR --explore K``, driven in headless Chromium (Debian's, through Playwright): what the
page draws is read back (``window.ftgnExplorer.drawn()``, scene coordinates) and compared with
the scene record, ``pipeline.render``'s edge segments and ``ftgn predict``'s submission file."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import sys
from collections.abc import Iterator
from html.parser import HTMLParser
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from typer.testing import CliRunner

from ftgn.cli.ftgn import app as ftgn_app
from ftgn.cli.prep import app as prep_app
from ftgn.modeling.checkpoints import load_checkpoint, model_from_checkpoint
from ftgn.modeling.evaluate import constant_velocity_scenes, scene_scores
from ftgn.modeling.export import read_forecasting_h5
from ftgn.modeling.model import ModelConfig
from ftgn.modeling.report.scene_facts import scene_rows
from ftgn.modeling.steps import scene_steps
from ftgn.modeling.train import TrainConfig, train
from ftgn.pipeline.av1.synth import SynthConfig, write_dataset
from ftgn.pipeline.cache.builder.driver import build_cache
from ftgn.pipeline.cache.index.scene_index import scene_index
from ftgn.pipeline.cache.read.split_reader import CacheSplit, open_cache
from ftgn.pipeline.config import CacheConfig, av2_scene_config
from ftgn.pipeline.explorer.page import DEFAULT_STEP_FRAMES, explorer_html, scene_payload
from ftgn.pipeline.records import SceneRecord, city_to_scene
from ftgn.pipeline.render import KIND_STYLE, agent_positions_at, edge_segments

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
LAYERS = ("lanes", "edges", "agents", "truth", "predictions")
MAX_PAGE_BYTES = 1_000_000
FIRST_DRAW_MS = 1000.0


@pytest.fixture(scope="module")
def world(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """A dense-profile synth cache (train 24, val 3, test 3 scenes) and a one-step checkpoint."""
    base = tmp_path_factory.mktemp("explore")
    raw = base / "raw"
    write_dataset(raw, SynthConfig.of_profile("dense", scenes=30, seed=11))
    cache = base / "cache"
    build_cache(raw, raw / "map_files", cache, config=CacheConfig(scenes_per_shard=8))
    run = base / "run"
    train(cache_root=cache, split="train", val_split=None, run_dir=run,
          model_config=ModelConfig(hidden=16),
          train_config=TrainConfig(batch_size=4, max_steps=1, num_workers=0, threads=1))  # fmt: skip
    return {"cache": cache, "ckpt": run / "last.pt", "base": base}


def busiest(split: CacheSplit) -> int:
    """The scene with the most agents (the most to compare)."""
    return int(np.argmax([split.scene(i).num_agents for i in range(len(split))]))


def invoke(app: Any, args: list[Any]) -> Any:
    r = CliRunner().invoke(app, [str(a) for a in args])
    assert r.exit_code == 0, r.output
    return r


def read_payload(html: str) -> dict[str, Any]:
    m = re.search(r'<script type="application/json" id="ftgn-scene">(.*?)</script>', html, re.S)
    assert m is not None
    data: dict[str, Any] = json.loads(m.group(1))
    return data


# ----------------------------------------------------------------------------- no browser


@pytest.mark.slow
def test_payload_holds_the_record_exactly(world: dict[str, Path]) -> None:
    """Every coordinate parses back to the record's float32; the edges are its node pairs; the
    JSON inside the page survives a title that tries to close the script element."""
    scene = open_cache(world["cache"], "val").scene(0)
    payload = scene_payload(scene, dt_s=0.1, title="</script><b>not markup</b>")
    html = explorer_html(payload)
    back = read_payload(html)
    assert back == payload
    assert "</script><b>" not in html.split('id="ftgn-scene">')[1].split("</script>")[0]
    for got, want in ((back["agents"]["xy"], scene.agent_xy), (back["lanes"]["xy"], scene.lane_xy),
                      (back["future"], scene.future_xy)):  # fmt: skip
        assert np.array_equal(np.asarray(got, np.float32).reshape(-1, 2), want)
    assert back["edges"]["src"] == scene.edge_src.tolist()
    assert back["edges"]["dst"] == scene.edge_dst.tolist()
    assert back["edges"]["offsets"] == scene.edge_offsets.tolist()
    assert back["agents"]["frame"] == scene.agent_frame.tolist()
    assert not re.search(r"(src|href)=['\"]?(https?:)?//", html)  # nothing from the network


def test_default_step_window_is_the_models() -> None:
    assert ModelConfig().time_split_size == DEFAULT_STEP_FRAMES


@pytest.mark.slow
def test_prep_explore_needs_no_torch(world: dict[str, Path], tmp_path: Path) -> None:
    """``ftgn-prep explore`` (facts and slices included) runs without loading torch; a scene it
    does not have is a usage error naming --scene."""
    out = tmp_path / "p.html"
    probe = ("import sys\nfrom ftgn.cli.prep import app\n"
             f"try:\n    app(['explore', '--cache', {str(world['cache'])!r}, '--scene', '0', "
             f"'--out', {str(out)!r}])\nexcept SystemExit as e:\n    assert not e.code, e.code\n"
             "print('torch' in sys.modules)")  # fmt: skip
    res = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True)
    assert res.stdout.strip().splitlines()[-1] == "False", res.stdout
    assert read_payload(out.read_text())["scene"]["split"] == "val"
    r = CliRunner().invoke(prep_app, ["explore", "--cache", str(world["cache"]), "--scene",
                                      "nope", "--split", "val", "--out", str(out)])  # fmt: skip
    assert r.exit_code == 2 and "--scene: no scene with id 'nope'" in r.output, r.output
    r = CliRunner().invoke(ftgn_app, ["eval", "--checkpoint", str(world["ckpt"]), "--cache",
                                      str(world["cache"]), "--explore", "2"])  # fmt: skip
    assert r.exit_code == 2 and "--explore: needs --report" in r.output, r.output


# ----------------------------------------------------------------------------- in Chromium


@pytest.fixture(scope="module")
def browser() -> Iterator[Any]:
    if CHROMIUM is None:
        pytest.skip("Chromium is not installed (apt-get install chromium)")
    sync_api = pytest.importorskip(
        "playwright.sync_api", reason="playwright is not installed (pip install -e '.[dev]')"
    )
    with sync_api.sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM)
        yield b
        b.close()


class Page:
    """One explorer page in the browser; every console error, page error and request other
    than the file itself is recorded."""

    def __init__(self, browser: Any, path: Path) -> None:
        self.page = browser.new_page(viewport={"width": 1100, "height": 760})
        self.errors: list[str] = []
        self.requests: list[str] = []
        self.page.on("console", lambda m: self.errors.append(m.text) if m.type == "error" else None)
        self.page.on("pageerror", lambda e: self.errors.append(str(e)))
        self.page.on("request", lambda r: self.requests.append(r.url))
        self.page.goto(path.resolve().as_uri())
        self.page.wait_for_function("document.documentElement.dataset.ready === '1'")

    def api(self, expression: str) -> Any:
        return self.page.evaluate(f"window.ftgnExplorer.{expression}")

    def drawn(self) -> dict[str, Any]:
        out: dict[str, Any] = self.api("drawn()")
        return out

    def shot(self) -> bytes:
        shot: bytes = self.page.locator("#view").screenshot()
        return shot

    def close(self) -> None:
        self.page.close()


def prep_page(world: dict[str, Path], tmp_path: Path, scene: str, split: str = "val") -> Path:
    out = tmp_path / f"{split}-{scene}.html"
    invoke(prep_app, ["explore", "--cache", world["cache"], "--scene", scene, "--split", split,
                      "--out", out])  # fmt: skip
    return out


def check_step(
    page: Page, scene: SceneRecord, t: int, step_frames: int = DEFAULT_STEP_FRAMES
) -> None:
    """What the page drew at step ``t`` is the record: the agents observed at t at their points
    (each by kind, the AGENT among them), the edges of t as ``render`` draws them, and the other
    frames of t's temporal-graph step; past the observed frames, the AGENT on its ground truth."""
    d = page.drawn()
    assert d["t"] == t == page.api("step()")
    t_obs = scene.obs_time_s.shape[0]
    agents = {a["agent"]: a for a in d["agents"]}
    if t >= t_obs:
        assert list(agents) == [0] and agents[0]["future"]
        got = np.array([agents[0]["x"], agents[0]["y"]], np.float32)
        assert np.array_equal(got, scene.future_xy[t - t_obs])
        assert d["edges"] == []
        return
    want = agent_positions_at(scene, scene.agent_xy, t)
    seen = np.flatnonzero(~np.isnan(want[:, 0]))
    assert sorted(agents) == seen.tolist() and 0 in agents
    for k, a in agents.items():
        assert np.array_equal(np.array([a["x"], a["y"]], np.float32), want[k]), (t, k)
        assert a["kind"] == KIND_STYLE[int(scene.agent_kind[k])][0]
        assert a["track"] == scene.agent_track_id[k]
    current = [e for e in d["edges"] if e["current"]]
    segs = np.array([[[e["x1"], e["y1"]], [e["x2"], e["y2"]]] for e in current], np.float32)
    assert np.array_equal(segs.reshape(-1, 2, 2),
                          edge_segments(scene, scene.agent_xy, scene.lane_xy, t))  # fmt: skip
    first = t // step_frames * step_frames
    window = range(first, min(first + step_frames, t_obs))
    for f in window:
        src, dst = scene.edges_at(f)
        assert sum(e["frame"] == f for e in d["edges"]) == int((src != dst).sum()), f
    assert {e["frame"] for e in d["edges"]} <= set(window)


@pytest.mark.slow
def test_agents_and_edges_are_where_the_record_says(
    browser: Any, world: dict[str, Path], tmp_path: Path
) -> None:
    val = open_cache(world["cache"], "val")
    i = busiest(val)
    scene = val.scene(i)
    page = Page(browser, prep_page(world, tmp_path, scene.scene_id))
    t_obs, t_fut = scene.obs_time_s.shape[0], scene.future_xy.shape[0]
    assert page.api("steps()") == t_obs + t_fut
    check_step(page, scene, t_obs - 1)  # where the page opens: the last observed frame
    page.page.locator("#step").fill("5")  # the slider, as a person drags it
    check_step(page, scene, 5)
    page.page.locator("#view").click()  # the keyboard: Home, then 6 steps on
    page.page.keyboard.press("Home")
    for _ in range(6):
        page.page.keyboard.press("ArrowRight")
    check_step(page, scene, 6)
    page.page.locator("#step").fill(str(t_obs + 7))
    check_step(page, scene, t_obs + 7)
    assert "future step 8 of 30" in page.page.locator("#clock").inner_text()
    assert page.errors == [] and page.requests == [page.page.url]
    page.close()


@pytest.mark.slow
def test_toggles_hide_and_show(browser: Any, world: dict[str, Path], tmp_path: Path) -> None:
    page = Page(browser, prep_page(world, tmp_path, "0"))
    before, shot = page.drawn(), page.shot()
    empty = {"lanes": ("lanes", 0), "edges": ("edges", []), "agents": ("agents", []),
             "truth": ("truth", [])}  # fmt: skip
    assert all(before[key] != none for key, none in empty.values())
    for layer, (key, none) in empty.items():
        page.page.locator(f'[data-layer="{layer}"]').click()
        hidden = page.drawn()
        assert page.api("shown()")[layer] is False and hidden[key] == none, layer
        assert page.shot() != shot, layer
        if layer == "agents":
            assert hidden["tracks"] == []
        page.page.locator(f'[data-layer="{layer}"]').click()
        assert page.drawn() == before and page.shot() == shot, layer
    assert not page.page.locator('[data-layer="predictions"]').is_visible()  # no checkpoint
    assert page.errors == []
    page.close()


@pytest.mark.slow
def test_steps_play_and_the_view_pans_and_zooms(
    browser: Any, world: dict[str, Path], tmp_path: Path
) -> None:
    """Screenshots at two steps differ; play advances and pause stops; the first view frames
    the AGENT's history and future with render's margin; wheel zooms, a drag pans, a
    double-click frames the AGENT again."""
    page = Page(browser, prep_page(world, tmp_path, "0"))
    scene = open_cache(world["cache"], "val").scene(0)
    last = page.shot()
    page.api("setStep(0)")
    assert page.shot() != last
    view = page.api("view()")
    pts = np.concatenate([scene.agent_points(0), scene.future_xy]).astype(np.float64)
    lo, hi = pts.min(0), pts.max(0)
    half = float((hi - lo).max()) / 2 + 10.0
    assert view["cx"] == pytest.approx((lo[0] + hi[0]) / 2)
    assert view["cy"] == pytest.approx((lo[1] + hi[1]) / 2)
    assert view["scale"] == pytest.approx(min(view["width"], view["height"]) / (2 * half))
    page.page.locator("#play").click()
    page.page.wait_for_function("window.ftgnExplorer.step() >= 3")
    page.page.locator("#play").click()
    assert page.api("playing()") is False
    stopped = page.api("step()")
    page.page.wait_for_timeout(300)
    assert page.api("step()") == stopped
    box = page.page.locator("#view").bounding_box()
    cx, cy = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2
    page.page.mouse.move(cx, cy)
    page.page.mouse.wheel(0, -300)
    page.page.wait_for_function(f"window.ftgnExplorer.view().scale > {view['scale'] * 1.2}")
    zoomed = page.api("view()")
    page.page.mouse.move(cx, cy)
    page.page.mouse.down()
    page.page.mouse.move(cx + 100, cy, steps=4)
    page.page.mouse.up()
    page.page.wait_for_timeout(100)
    moved = page.api("view()")
    assert moved["cx"] == pytest.approx(zoomed["cx"] - 100 / zoomed["scale"])
    page.page.locator("#view").dblclick()
    back = page.api("view()")
    assert back["cx"] == pytest.approx(view["cx"]) and back["scale"] == pytest.approx(view["scale"])
    assert page.errors == []
    page.close()


@pytest.mark.slow
def test_a_test_split_scene_has_no_future(
    browser: Any, world: dict[str, Path], tmp_path: Path
) -> None:
    scene = open_cache(world["cache"], "test").scene(0)
    page = Page(browser, prep_page(world, tmp_path, scene.scene_id, "test"))
    assert page.api("steps()") == scene.obs_time_s.shape[0]
    check_step(page, scene, scene.obs_time_s.shape[0] - 1)
    assert not page.page.locator('[data-layer="truth"]').is_visible()
    facts = dict(read_payload(page.page.content())["facts"])
    assert facts["turns"] == "—" and facts["city"] == scene.city
    assert page.errors == []
    page.close()


@pytest.mark.slow
def test_checkpoint_page_shows_ftgn_predict(
    browser: Any, world: dict[str, Path], tmp_path: Path
) -> None:
    """The K drawn trajectories are ``ftgn predict``'s (its h5 holds float32 city coordinates:
    equal to that rounding), with its probabilities; the metrics are ``ftgn eval``'s for the
    scene, constant velocity's beside them."""
    val = open_cache(world["cache"], "val")
    i = busiest(val)
    scene = val.scene(i)
    h5 = tmp_path / "val.h5"
    invoke(ftgn_app, ["predict", "--checkpoint", world["ckpt"], "--cache", world["cache"],
                      "--split", "val", "--out", h5])  # fmt: skip
    trajectories, probabilities = read_forecasting_h5(h5)
    assert probabilities is not None
    out = tmp_path / "model.html"
    invoke(ftgn_app, ["explore", "--checkpoint", world["ckpt"], "--cache", world["cache"],
                      "--scene", scene.scene_id, "--out", out])  # fmt: skip
    page = Page(browser, out)
    d = page.drawn()
    model = model_from_checkpoint(load_checkpoint(world["ckpt"])).eval()
    assert len(d["predictions"]) == model.config.num_modes
    want = city_to_scene(trajectories[int(scene.scene_id)], scene.origin_city_xy,
                         scene.rotation_rad)  # fmt: skip
    for p in d["predictions"]:
        got = np.asarray(p["xy"]).reshape(-1, 2)
        np.testing.assert_allclose(got, want[p["mode"]], rtol=0, atol=5e-4)
        assert p["probability"] == pytest.approx(probabilities[int(scene.scene_id)][p["mode"]],
                                                 rel=1e-5)  # fmt: skip
    shown = read_payload(page.page.content())["prediction"]["metrics"]
    ids, per_scene = scene_scores(model, val, max_scenes=None)
    row = ids.index(scene.scene_id)
    name = f"{world['ckpt'].parent.name}/{world['ckpt'].name}"
    for k in ("minADE", "minFDE", "MR"):
        assert shown[name][k] == pytest.approx(float(per_scene[k][row]), rel=1e-5, abs=1e-6)
    base = constant_velocity_scenes([scene], scene_steps(val), "av1")
    assert shown["constant velocity (K=1)"]["minFDE"] == float(base["minFDE"][0])
    cells = page.page.locator("#metrics tbody tr").first.inner_text()
    assert f"{shown[name]['minFDE']:.3f}" in cells
    shot = page.shot()
    page.page.locator('[data-layer="predictions"]').click()
    assert page.drawn()["predictions"] == [] and page.shot() != shot
    page.page.locator('[data-layer="predictions"]').click()
    assert page.shot() == shot
    page.api(f"setStep({scene.obs_time_s.shape[0] + 29})")  # the last future step
    assert len(page.drawn()["predictions"]) == model.config.num_modes
    assert page.errors == []
    page.close()


class Links(HTMLParser):
    def __init__(self) -> None:
        super().__init__()
        self.hrefs: list[str] = []

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        href = dict(attrs).get("href")
        if tag == "a" and href:
            self.hrefs.append(href)


@pytest.mark.slow
def test_report_links_its_worst_scenes_to_their_pages(
    browser: Any, world: dict[str, Path], tmp_path: Path
) -> None:
    """``--explore 3 --worst 2``: three pages, the gallery's two link theirs, the failure
    section links all three by kind; each page has the report's predictions and the report's
    slices of the scene, the ones a page of the whole split gives it too."""
    report = tmp_path / "report"
    invoke(ftgn_app, ["eval", "--checkpoint", world["ckpt"], "--cache", world["cache"],
                      "--split", "train", "--report", report, "--worst", "2", "--explore", "3"])  # fmt: skip
    data = json.loads((report / "report.json").read_text())
    explored, gallery = data["failures"]["explored"], data["failures"]["worst"]
    assert [e["rank"] for e in explored] == [1, 2, 3]
    assert [g["explore"] for g in gallery] == [e["page"] for e in explored[:2]]
    assert sorted(p.name for p in (report / "explore").iterdir()) == sorted(
        Path(e["page"]).name for e in explored
    )
    links = Links()
    links.feed((report / "index.html").read_text())
    assert set(links.hrefs) == {e["page"] for e in explored}
    train_split = open_cache(world["cache"], "train")
    table = scene_index(world["cache"])
    dt = scene_steps(train_split).dt_s
    for e in explored:
        scene = train_split.scene(e["index"])
        _, standalone = scene_rows(scene, e["index"], table, dt)
        assert [list(s) for s in standalone] == e["slices"]
    page = Page(browser, report / explored[0]["page"])
    d = page.drawn()
    assert [p["probability"] for p in sorted(d["predictions"], key=lambda p: p["mode"])] == (
        gallery[0]["probabilities"]
    )
    assert dict(read_payload(page.page.content())["slices"]) == dict(explored[0]["slices"])
    page.page.locator("nav a").click()
    page.page.wait_for_url(re.compile(r"index\.html$"))
    assert page.errors == []
    page.close()


@pytest.mark.slow
def test_a_dense_page_is_small_and_draws_fast(
    browser: Any, world: dict[str, Path], tmp_path: Path
) -> None:
    """The scene with the most temporal edges of the cache: under 1 MB and drawn (from the
    start of navigation) within a second, the best of three loads."""
    best: tuple[int, str, str] = (-1, "", "")
    for split in ("train", "val", "test"):
        data = open_cache(world["cache"], split)
        for i in range(len(data)):
            s = data.scene(i)
            best = max(best, (s.num_edges, split, s.scene_id))
    out = prep_page(world, tmp_path, best[2], best[1])
    assert out.stat().st_size < MAX_PAGE_BYTES
    times = []
    for _ in range(3):
        page = Page(browser, out)
        times.append(page.api("firstDrawMs"))
        assert page.errors == []
        page.close()
    assert min(times) < FIRST_DRAW_MS, times


@pytest.mark.slow
def test_a_real_argoverse_2_scene(browser: Any, shared_data: Path, tmp_path: Path) -> None:
    """The real AV2 scenario (58 tracks, 50 observed and 60 future steps at 10 Hz), with a step
    window of 5 frames: drawn as its record says at three steps, the page well under 1 MB."""
    from av2_sample import copy_scenario, sample_dir

    copy_scenario(sample_dir(shared_data), tmp_path / "raw" / "val")
    cache = tmp_path / "av2"
    build_cache(tmp_path / "raw", None, cache,
                config=CacheConfig(format="av2", scene=av2_scene_config()))  # fmt: skip
    out = tmp_path / "av2.html"
    invoke(prep_app, ["explore", "--cache", cache, "--scene", "0", "--out", out,
                      "--step-frames", "5"])  # fmt: skip
    assert out.stat().st_size < MAX_PAGE_BYTES
    scene = open_cache(cache, "val").scene(0)
    page = Page(browser, out)
    assert page.api("steps()") == 50 + 60
    for t in (49, 12, 50 + 59):
        page.api(f"setStep({t})")
        check_step(page, scene, t, step_frames=5)
    assert page.errors == []
    page.close()
