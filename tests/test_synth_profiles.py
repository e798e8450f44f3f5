"""``ftgn-prep synth --profile``: the demo profile writes what it always wrote (the golden inputs
are synth seed 5), the dense profile writes the denser held-out distribution of issue #15."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from golden_lib import unpack_inputs
from typer.testing import CliRunner

from ftgn.cli.prep import app
from ftgn.errors import ConfigError
from ftgn.pipeline.av1.sequence import read_sequence
from ftgn.pipeline.av1.synth import (
    SYNTH_RECORD,
    SynthConfig,
    city_maps,
    scene_text,
    write_dataset,
)
from ftgn.pipeline.config import SceneConfig
from ftgn.pipeline.format_registry import get_format
from ftgn.pipeline.scene import build_scene


@pytest.mark.slow  # synthesizes the 40 golden scenes and both demo maps
def test_demo_profile_is_byte_identical_to_the_golden_inputs(tmp_path: Path) -> None:
    golden = unpack_inputs(tmp_path / "golden")
    raw = tmp_path / "raw"
    r = CliRunner().invoke(app, ["synth", str(raw), "--scenes", "40", "--seed", "5",
                                 "--profile", "demo"])  # fmt: skip
    assert r.exit_code == 0, r.output
    want = sorted(p.relative_to(golden) for p in golden.rglob("*") if p.is_file())
    assert want and any(p.suffix == ".xml" for p in want)
    for rel in want:
        assert (raw / rel).read_bytes() == (golden / rel).read_bytes(), rel
    # The record of a demo synth is the one it was before profiles existed: no profile key.
    assert "profile" not in json.loads((raw / SYNTH_RECORD).read_text())["config"]
    assert SynthConfig.of_profile("demo", scenes=40, seed=5) == SynthConfig(scenes=40, seed=5)


def _scenes(config: SynthConfig, raw: Path) -> tuple[np.ndarray, np.ndarray]:
    write_dataset(raw, config)
    cfg = SceneConfig()
    av1 = get_format("av1")
    maps = av1.open_maps(av1.map_files(raw / "map_files"))
    agents, lanes = [], []
    for f in sorted((raw / "train" / "data").glob("*.csv")):
        seq = read_sequence(f, "train", cfg)
        scene = build_scene(seq, maps[seq.city], "train", cfg)
        agents.append(scene.num_agents)
        lanes.append(scene.num_lanes)
    return np.array(agents), np.array(lanes)


@pytest.mark.slow  # builds the two dense city maps (over 10,000 lane segments each)
def test_dense_profile_is_denser(tmp_path: Path) -> None:
    dense = SynthConfig.of_profile("dense", scenes=40, seed=3)
    cities = city_maps(dense)
    assert all(c.n_lanes >= 10_000 for c in cities.values()), {
        n: c.n_lanes for n, c in cities.items()
    }
    agents, lanes = _scenes(dense, tmp_path / "dense")
    demo_agents, demo_lanes = _scenes(SynthConfig(scenes=40, seed=3), tmp_path / "demo")
    # The dense distribution: ~23 agents and ~105 lanes a scene, vs ~15 and ~72 for the demo.
    assert 19 <= np.median(agents) <= 27 and 90 <= np.median(lanes) <= 125, (agents, lanes)
    assert np.median(agents) > 1.3 * np.median(demo_agents)
    assert np.median(lanes) > 1.3 * np.median(demo_lanes)
    record = json.loads((tmp_path / "dense" / SYNTH_RECORD).read_text())
    assert record["config"]["profile"] == "dense" and record["config"]["max_vehicles"] > 24
    # The same dense scene again is the same bytes.
    assert scene_text(dense, 3) == scene_text(dense, 3)


def test_unknown_profile_is_refused() -> None:
    with pytest.raises(ConfigError, match="unknown profile 'huge'"):
        SynthConfig.of_profile("huge")
    with pytest.raises(ConfigError, match="unknown profile"):
        SynthConfig(profile="huge")


def test_another_profile_is_another_synth(tmp_path: Path) -> None:
    """A dense synth into a folder of the same demo synth is refused (two datasets)."""
    write_dataset(tmp_path, SynthConfig(scenes=3, seed=1))
    with pytest.raises(ConfigError, match="profile dense"):
        write_dataset(tmp_path, SynthConfig.of_profile("dense", scenes=3, seed=1))
