"""``ftgn eval --report DIR --compare CKPT2`` end to end on a tiny synth cache: the overall row is
``ftgn eval``'s, the page holds the same numbers as report.json, every gallery image exists, the
facts agree with the scene index, and headless Chromium shows the page with every image loaded."""

from __future__ import annotations

import dataclasses
import json
import re
import shutil
import subprocess
from html.parser import HTMLParser
from pathlib import Path
from typing import Any, cast

import numpy as np
import pytest
from typer.testing import CliRunner

from ftgn.cli.ftgn import app
from ftgn.modeling.checkpoints import load_checkpoint, model_from_checkpoint
from ftgn.modeling.evaluate import constant_velocity_metrics, evaluate
from ftgn.modeling.model import ModelConfig
from ftgn.modeling.report import motion
from ftgn.modeling.report.collect import scene_set
from ftgn.modeling.report.contents import BASELINE
from ftgn.modeling.train import TrainConfig, train
from ftgn.pipeline.av1.synth import SynthConfig, write_dataset
from ftgn.pipeline.cache.builder.driver import build_cache
from ftgn.pipeline.cache.index.scene_index import scene_index
from ftgn.pipeline.cache.read.split_reader import open_cache
from ftgn.pipeline.config import CacheConfig

pytestmark = pytest.mark.slow
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")


@pytest.fixture(scope="module")
def world(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    base = tmp_path_factory.mktemp("report")
    raw = base / "raw"
    write_dataset(raw, SynthConfig(scenes=40, seed=5))
    cache = base / "cache"
    build_cache(raw, raw / "map_files", cache, config=CacheConfig(scenes_per_shard=8))
    tc = TrainConfig(batch_size=4, max_steps=2, num_workers=0, threads=1)
    out = {"cache": cache}
    for name, cfg in (("a", ModelConfig.table1_row(1)), ("b", ModelConfig.table1_row(7))):
        run = base / f"row-{name}"
        train(cache_root=cache, split="train", val_split=None, run_dir=run,
              model_config=dataclasses.replace(cfg, hidden=16, tg_residual=name == "b"),
              train_config=tc)  # fmt: skip
        out[name] = run / "last.pt"
    report = base / "report"
    r = CliRunner().invoke(app, ["eval", "--checkpoint", str(out["a"]), "--cache", str(cache),
                                 "--split", "train", "--report", str(report), "--compare",
                                 str(out["b"]), "--worst", "5", "--batch-size", "7"])  # fmt: skip
    assert r.exit_code == 0, r.output
    out["report"] = report
    return out


def data(world: dict[str, Path]) -> dict[str, Any]:
    loaded: dict[str, Any] = json.loads((world["report"] / "report.json").read_text())
    return loaded


def test_overall_row_is_eval(world: dict[str, Path]) -> None:
    d = data(world)
    split = open_cache(world["cache"], "train")
    assert d["scenes"] == len(split)
    for name, ckpt in zip(d["models"], (world["a"], world["b"]), strict=True):
        model = model_from_checkpoint(load_checkpoint(ckpt)).eval()
        assert d["overall"]["models"][name] == evaluate(model, split, batch_size=7)  # bit for bit
    assert d["overall"]["models"][BASELINE] == constant_velocity_metrics(split)
    a, b = d["models"]
    for k, v in d["overall"]["difference"].items():
        assert v == d["overall"]["models"][b][k] - d["overall"]["models"][a][k]
    # And the table `ftgn eval --json` prints (with --report too: the same rows).
    r = CliRunner().invoke(app, ["eval", "--checkpoint", str(world["a"]), "--cache",
                                 str(world["cache"]), "--split", "train", "--json",
                                 "--batch-size", "7"])  # fmt: skip
    assert r.exit_code == 0, r.output
    printed = json.loads(r.stdout)
    assert printed["FTGN"] == d["overall"]["models"][a]
    assert printed[BASELINE] == d["overall"]["models"][BASELINE]


def test_slices_partition_the_scenes(world: dict[str, Path]) -> None:
    d = data(world)
    names = [t["name"] for t in d["slices"]]
    assert names == ["city", "speed", "maneuver", "speed_change", "agents", "lanes"]
    for t in d["slices"]:
        if t["name"] != "speed":  # speed may be NaN for no scene here; every scene has a bin
            assert sum(r["scenes"] for r in t["rows"]) == d["scenes"], t["name"]
        for r in t["rows"]:
            assert set(r["models"]) == {*d["models"], BASELINE}
            # A slice's scene-weighted means add up to the overall mean.
    for t in d["slices"]:
        total = sum(r["scenes"] * r["models"][BASELINE]["minFDE"] for r in t["rows"])
        assert total / d["scenes"] == pytest.approx(d["overall"]["models"][BASELINE]["minFDE"])


def test_facts_agree_with_the_scene_index(world: dict[str, Path]) -> None:
    split = open_cache(world["cache"], "train")
    facts = scene_set(split).facts
    ix = scene_index(world["cache"]).filter(~ix_quarantined()).filter(split_is("train"))
    np.testing.assert_allclose(facts.speed_mps, ix["agent_speed_mps"].to_numpy(), rtol=1e-12)
    stops = ix["agent_stops"].to_numpy()
    assert ((facts.maneuver == motion.STOP) == stops).all()
    turns = ix["agent_turns"].to_numpy()
    turning = np.isin(facts.maneuver, [motion.LEFT, motion.RIGHT, motion.UTURN])
    assert (turning == (turns & ~stops)).all()
    assert (facts.agents == ix["num_agents"].to_numpy()).all()
    assert (facts.lanes == ix["num_lanes"].to_numpy()).all()


def ix_quarantined() -> Any:
    import polars as pl

    return pl.col("quarantined")


def split_is(name: str) -> Any:
    import polars as pl

    return pl.col("split") == name


class Tables(HTMLParser):
    """Every table's column names (the sortable headers' ``data-name``), its body rows (the
    cells' ``data-v`` or text) and every image source of a page."""

    def __init__(self) -> None:
        super().__init__()
        self.heads: list[list[str]] = []
        self.tables: list[list[list[str]]] = []
        self.images: list[str] = []
        self._cell: list[str] | None = None

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        a = dict(attrs)
        if tag == "table":
            self.heads.append([])
            self.tables.append([])
        elif tag == "th" and a.get("data-name") is not None:
            self.heads[-1].append(str(a["data-name"]))
        elif tag == "tr" and self.tables:
            self.tables[-1].append([])
        elif tag == "td":
            self._cell = [cast(str, a["data-v"])] if a.get("data-v") is not None else []
        elif tag == "img":
            self.images.append(str(a["src"]))

    def handle_data(self, text: str) -> None:
        if self._cell is not None and not self._cell[:1]:
            self._cell.append(text)

    def handle_endtag(self, tag: str) -> None:
        if tag == "td" and self._cell is not None:
            self.tables[-1][-1].append("".join(self._cell))
            self._cell = None

    def rows(self, t: int) -> list[dict[str, str]]:
        """Table ``t``'s body rows as {column name: cell}."""
        return [dict(zip(self.heads[t], r, strict=True)) for r in self.tables[t] if r]


def test_page_holds_the_json_numbers_and_images(world: dict[str, Path]) -> None:
    d = data(world)
    page = Tables()
    page.feed((world["report"] / "index.html").read_text())
    assert len(page.tables) == 1 + len(d["slices"]) + 1  # overall, slices, failures
    a, b = d["models"]
    (cells,) = page.rows(0)
    assert float(cells["minFDE₆ A"]) == d["overall"]["models"][a]["minFDE"]
    assert float(cells["brier-minFDE₆ B"]) == d["overall"]["models"][b]["brier-minFDE"]
    assert float(cells["MR₆ B−A"]) == d["overall"]["difference"]["MR"]
    assert float(cells["minADE₆ CV"]) == d["overall"]["models"][BASELINE]["minADE"]
    for t, s in enumerate(d["slices"], start=1):
        rows = page.rows(t)
        assert [r[s["name"]] for r in rows] == [r["slice"] for r in s["rows"]]
        for c, r in zip(rows, s["rows"], strict=True):
            assert int(c["scenes"]) == r["scenes"]
            assert float(c["minFDE₆ B"]) == r["models"][b]["minFDE"]
            assert float(c["minFDE₆ B−A"]) == r["difference"]["minFDE"]
    counts = {r["kind"]: int(r[f"{a} scenes"]) for r in page.rows(len(page.tables) - 1)}
    assert counts == d["failures"]["counts"][a]
    assert sum(counts.values()) == d["scenes"]
    worst = d["failures"]["worst"]
    assert len(worst) == 5
    assert page.images == [g["image"] for g in worst]
    fde = [g["metrics"]["minFDE"] for g in worst]
    assert fde == sorted(fde, reverse=True)
    for g in worst:
        png = world["report"] / g["image"]
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert len(g["probabilities"]) == len(g["pred_maneuvers"]) == 6
    assert not re.search(r"(src|href)=['\"]?(https?:)?//", (world["report"] / "index.html")
                         .read_text())  # fmt: skip  # nothing from the network


def test_rerun_replaces_the_report(world: dict[str, Path], tmp_path: Path) -> None:
    out = tmp_path / "r"
    shutil.copytree(world["report"], out)
    (out / "worst" / "stale.png").write_bytes(b"old")
    r = CliRunner().invoke(app, ["eval", "--checkpoint", str(world["a"]), "--cache",
                                 str(world["cache"]), "--split", "train", "--report", str(out),
                                 "--worst", "2", "--max-scenes", "9"])  # fmt: skip
    assert r.exit_code == 2 and "--overwrite" in r.output  # never replaced silently
    r = CliRunner().invoke(app, ["eval", "--checkpoint", str(world["a"]), "--cache",
                                 str(world["cache"]), "--split", "train", "--report", str(out),
                                 "--worst", "2", "--max-scenes", "9", "--overwrite"])  # fmt: skip
    assert r.exit_code == 0, r.output
    d = json.loads((out / "report.json").read_text())
    assert d["scenes"] == 9 and d["compare"] is None
    assert sorted(p.name for p in (out / "worst").iterdir()) == sorted(
        Path(g["image"]).name for g in d["failures"]["worst"]
    )


@pytest.mark.skipif(CHROMIUM is None, reason="Chromium is not installed (apt-get install chromium)")
def test_chromium_shows_the_page(world: dict[str, Path], tmp_path: Path) -> None:
    """Open the page as a person would, in headless Chromium: a screenshot, and the DOM after
    load says every image loaded (each <img> marks itself on load or error)."""
    page = (world["report"] / "index.html").resolve().as_uri()
    flags = [str(CHROMIUM), "--headless", "--no-sandbox", "--disable-gpu",
             "--allow-file-access-from-files", "--virtual-time-budget=5000",
             f"--user-data-dir={tmp_path / 'profile'}"]  # fmt: skip
    shot = tmp_path / "page.png"
    subprocess.run([*flags, f"--screenshot={shot}", "--window-size=1400,2400", page],
                   check=True, capture_output=True, timeout=120)  # fmt: skip
    assert shot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and shot.stat().st_size > 10_000
    dom = subprocess.run([*flags, "--dump-dom", page], check=True, capture_output=True,
                         text=True, timeout=120).stdout  # fmt: skip
    images = re.findall(r"<img [^>]*>", dom)
    assert len(images) == len(data(world)["failures"]["worst"])
    assert all('data-loaded="1"' in img for img in images), images
    assert dom.count("<table") == 2 + len(data(world)["slices"])
    assert "sortable" in dom
