"""Argoverse 2 end to end from the command line, and the AV2 submission against ``av2``.

``ftgn-prep synth --format av2`` → ``build-cache`` → ``ftgn train`` (a few steps) → ``eval`` (AV2
metrics next to constant velocity) → ``predict`` (the AV2 challenge parquet, loaded back with
``ChallengeSubmission.from_parquet``) → ``render``, all with UUID scenario ids. Plus: every file
the AV2 generator writes loads with ``av2`` and builds into a cache with nothing quarantined.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from av2_reference import av2_module
from typer.testing import CliRunner

from ftgn.cli.ftgn import app as ftgn_app
from ftgn.cli.prep import app as prep_app
from ftgn.modeling.checkpoints import load_checkpoint, model_from_checkpoint
from ftgn.modeling.evaluate import predict
from ftgn.modeling.export_av2 import read_av2_submission, write_av2_submission
from ftgn.modeling.metrics_av2 import AV2_KEYS
from ftgn.pipeline.av2.synth import Av2SynthConfig, write_av2_dataset
from ftgn.pipeline.cache.builder.driver import build_cache
from ftgn.pipeline.cache.read.split_reader import open_cache
from ftgn.pipeline.config import CacheConfig, av2_scene_config

MIN_PNG_BYTES = 20_000


def _run(app: Any, args: list[Any]) -> str:
    r = CliRunner().invoke(app, [str(a) for a in args])
    assert r.exit_code == 0, r.output
    return str(r.stdout)


def _from_parquet(path: Path) -> dict[str, tuple[np.ndarray, dict[str, np.ndarray]]]:
    """``ChallengeSubmission.from_parquet``'s predictions, keyed by plain scenario id (under
    pandas 2 a one-key groupby yields one-element tuples)."""
    sub = av2_module("datasets.motion_forecasting.eval.submission")
    loaded = sub.ChallengeSubmission.from_parquet(path).predictions

    def key(k: Any) -> str:
        return str(k[0] if isinstance(k, tuple) else k)

    return {
        key(s): (p, {key(t): v for t, v in tracks.items()}) for s, (p, tracks) in loaded.items()
    }


def _assert_same(ref_p: np.ndarray, ref_traj: np.ndarray, p: np.ndarray, traj: np.ndarray) -> None:
    """av2's loader sorts by descending probability (pandas' unstable sort: equal probabilities
    may swap), so compare (probability, trajectory) pairs: each of ours exactly once."""
    assert ref_traj.shape == traj.shape and np.all(np.diff(ref_p) <= 0)
    match = [next(j for j in range(len(traj)) if np.array_equal(t, traj[j])) for t in ref_traj]
    assert sorted(match) == list(range(len(traj)))
    np.testing.assert_allclose(ref_p, p[match], rtol=0, atol=1e-15)


def test_submission_round_trips_through_av2(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    ids = [f"{i:08x}-0000-4000-8000-000000000000" for i in range(5)]
    traj = {s: rng.normal(0, 50, (6, 60, 2)) + 1e3 for s in ids}
    probs = {s: rng.dirichlet(np.ones(6)) for s in ids}
    probs[ids[0]] = np.full(6, 1 / 6)  # ties keep their order
    probs[ids[1]] = np.array([3.0, 1, 1, 1, 1, 1])  # any scale: normalized on writing
    tracks = {s: str(100 + i) for i, s in enumerate(ids)}
    path = write_av2_submission(tmp_path / "s.parquet", traj, probs, tracks)
    ours_t, ours_p, ours_tracks = read_av2_submission(path)
    ref = _from_parquet(path)
    assert list(ours_t) == ids and set(ref) == set(ids) and ours_tracks == tracks
    for s in ids:
        p = probs[s] / probs[s].sum()
        order = np.argsort(-p, kind="stable")
        ref_p, ref_tracks = ref[s]
        assert list(ref_tracks) == [tracks[s]]
        _assert_same(ref_p, ref_tracks[tracks[s]], p, traj[s])
        np.testing.assert_array_equal(ours_p[s], p[order])
        np.testing.assert_array_equal(ours_t[s], traj[s][order])


@pytest.fixture(scope="module")
def synth_raw(tmp_path_factory: pytest.TempPathFactory) -> Path:
    raw = tmp_path_factory.mktemp("av2e2e") / "raw"
    _run(prep_app, ["synth", raw, "--format", "av2", "--scenes", 14, "--seed", 2])
    return raw


def test_every_generated_file_loads_in_av2_and_builds_cleanly(
    synth_raw: Path, tmp_path: Path
) -> None:
    ser = av2_module("datasets.motion_forecasting.scenario_serialization")
    map_api = av2_module("map.map_api")
    counts = Av2SynthConfig(scenes=14, seed=2).split_counts()
    for split, n in counts.items():
        folders = sorted(p for p in (synth_raw / split).iterdir() if p.is_dir())
        assert len(folders) == n
        for folder in folders:
            sid = folder.name
            assert sorted(p.name for p in folder.iterdir()) == [
                f"log_map_archive_{sid}.json", f"scenario_{sid}.parquet",
            ]  # fmt: skip
            sc = ser.load_argoverse_scenario_parquet(folder / f"scenario_{sid}.parquet")
            assert sc.scenario_id == sid and len(sc.timestamps_ns) == 110
            steps = {s.timestep for t in sc.tracks for s in t.object_states}
            assert max(steps) == (49 if split == "test" else 109)
            focal = next(t for t in sc.tracks if t.track_id == sc.focal_track_id)
            assert focal.category.name == "FOCAL_TRACK"
            assert len(focal.object_states) == (50 if split == "test" else 110)
            m = map_api.ArgoverseStaticMap.from_json(folder / f"log_map_archive_{sid}.json")
            assert m.vector_lane_segments and m.vector_drivable_areas
    report = build_cache(synth_raw, None, tmp_path / "cache",
                         config=CacheConfig(format="av2", scene=av2_scene_config()))  # fmt: skip
    assert report.quarantined == [] and report.scenes == sum(counts.values())


@pytest.mark.slow  # builds, trains, evaluates, predicts and renders through the CLI
def test_av2_end_to_end_from_the_cli(synth_raw: Path, tmp_path: Path) -> None:
    cache, run = tmp_path / "cache", tmp_path / "run"
    _run(prep_app, ["build-cache", synth_raw, "--format", "av2", "--cache", cache,
                    "--workers", 0])  # fmt: skip
    counts = Av2SynthConfig(scenes=14, seed=2).split_counts()
    for split, n in counts.items():
        assert len(open_cache(cache, split)) == n
    _run(ftgn_app, ["train", "--cache", cache, "--out", run, "--hidden", 16, "--batch-size", 4,
                    "--max-steps", 2, "--workers", 0, "--threads", 1])  # fmt: skip
    ckpt = run / "last.pt"
    rows = json.loads(_run(ftgn_app, ["eval", "--checkpoint", ckpt, "--cache", cache,
                                      "--split", "val", "--json"]))  # fmt: skip
    assert set(rows) == {"FTGN", "constant velocity (K=1)"}
    for metrics in rows.values():
        assert set(metrics) == set(AV2_KEYS) and all(np.isfinite(list(metrics.values())))
    cv = rows["constant velocity (K=1)"]  # one trajectory: K = 1 and K = 6 agree
    assert cv["minFDE"] == cv["minFDE1"] and cv["brier-minFDE"] == cv["minFDE"]

    out = tmp_path / "submission.parquet"
    _run(ftgn_app, ["predict", "--checkpoint", ckpt, "--cache", cache, "--split", "test",
                    "--out", out])  # fmt: skip
    test = open_cache(cache, "test")
    model = model_from_checkpoint(load_checkpoint(ckpt))
    want = {sid: (p.trajectories[i], p.probabilities[i])
            for p in predict(model, test) for i, sid in enumerate(p.scene_ids)}  # fmt: skip
    ref = _from_parquet(out)
    assert set(ref) == set(want) == {test.scene(i).scene_id for i in range(len(test))}
    for i in range(len(test)):
        s = test.scene(i)
        traj, probs = want[s.scene_id]
        ref_p, ref_tracks = ref[s.scene_id]
        assert list(ref_tracks) == [s.agent_track_id[0]]  # the focal track
        _assert_same(ref_p, ref_tracks[s.agent_track_id[0]], probs / probs.sum(), traj)

    val = open_cache(cache, "val")
    scene_id = val.scene(0).scene_id
    png = tmp_path / "p.png"
    _run(ftgn_app, ["render", "--checkpoint", ckpt, "--cache", cache, "--scene", scene_id,
                    "--out", png])  # fmt: skip
    assert png.stat().st_size > MIN_PNG_BYTES


@pytest.mark.slow  # the second write spawns two worker processes
def test_synth_av2_is_deterministic_for_any_worker_count(tmp_path: Path) -> None:
    cfg = Av2SynthConfig(scenes=6, seed=9)
    a, b = tmp_path / "a", tmp_path / "b"
    write_av2_dataset(a, cfg)
    write_av2_dataset(b, cfg, workers=2)
    files = sorted(p.relative_to(a) for p in a.rglob("*") if p.is_file())
    assert files == sorted(p.relative_to(b) for p in b.rglob("*") if p.is_file())
    for f in files:
        assert (a / f).read_bytes() == (b / f).read_bytes(), f
