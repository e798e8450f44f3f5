"""Argoverse 2 input on the real sample in ../shared/data/av2: reader, map, scene, cache, model.

The sample (one scenario of 58 tracks x 110 steps in austin, and its 71-lane local map) is read
in place or copied into tmp folders, never into the repository. Argoverse data: CC BY-NC-SA 4.0,
Argo AI.
"""

from __future__ import annotations

import json
import shutil
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq
import pytest
import shapely
import torch
from typer.testing import CliRunner

from ftgn.cli.prep import app as prep_app
from ftgn.cli.prep.build_cache import load_config
from ftgn.errors import ConfigError, MapError, ScenarioFormatError, SequenceError
from ftgn.modeling.evaluate import evaluate, predict
from ftgn.modeling.metrics import batch_metrics
from ftgn.modeling.model import ModelConfig
from ftgn.modeling.train import TrainConfig, load_checkpoint, model_from_checkpoint, train
from ftgn.pipeline.av2.map import map_file_for, read_map, resample_polylines
from ftgn.pipeline.av2.scenario import read_scenario
from ftgn.pipeline.cache import manifest as mf
from ftgn.pipeline.cache.reader import open_cache
from ftgn.pipeline.cache.shard import SHARD_SCHEMA
from ftgn.pipeline.cache.verify import verify_cache
from ftgn.pipeline.config import AV2_CITIES, CacheConfig, SceneConfig, av2_scene_config
from ftgn.pipeline.formats import detect_format, get_format
from ftgn.pipeline.maps import MapStore, resample_polyline
from ftgn.pipeline.records import AgentKind, ObjectType, TrackCategory, TurnDirection
from ftgn.pipeline.render import render_scene

SCENARIO_ID = "0a1e6f0a-1817-4a98-b02e-db8c9327d151"
FOCAL = "138951"
CFG = av2_scene_config()
MIN_PNG_BYTES = 20_000


def copy_scenario(src: Path, split_dir: Path, scenario_id: str = SCENARIO_ID) -> Path:
    """Copy the sample's two files (not their read-only modes) to ``split_dir/<id>/``; returns
    the scenario parquet."""
    dst = split_dir / scenario_id
    dst.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(
        src / f"scenario_{SCENARIO_ID}.parquet", dst / f"scenario_{scenario_id}.parquet"
    )
    shutil.copyfile(
        src / f"log_map_archive_{SCENARIO_ID}.json", dst / f"log_map_archive_{scenario_id}.json"
    )
    return dst / f"scenario_{scenario_id}.parquet"


@pytest.fixture(scope="session")
def av2_dir(shared_data: Path) -> Path:
    d = shared_data / "av2" / SCENARIO_ID
    if not d.is_dir():
        pytest.skip(f"the AV2 sample is not at {d} (see shared/data/README.md)")
    return d


@pytest.fixture(scope="session")
def parquet(av2_dir: Path) -> Path:
    return av2_dir / f"scenario_{SCENARIO_ID}.parquet"


@pytest.fixture(scope="session")
def map_json(av2_dir: Path) -> Path:
    return av2_dir / f"log_map_archive_{SCENARIO_ID}.json"


@pytest.fixture(scope="module")
def scene(parquet: Path):  # type: ignore[no-untyped-def]
    return get_format("av2").read_scene(parquet, "val", CFG, MapStore({}))


# ----------------------------------------------------------------------------- reader


def test_enum_tables_match_the_schema() -> None:
    enums = SHARD_SCHEMA["enums"]
    assert enums["object_type"] == {t.name.lower(): int(t) for t in ObjectType}
    assert enums["track_category"] == {c.name: int(c) for c in TrackCategory}
    assert enums["city"]["MIA"] == 0 and enums["city"]["PIT"] == 1
    assert set(AV2_CITIES) <= set(enums["city"])


def test_reads_tracks_in_documented_order(parquet: Path) -> None:
    raw = read_scenario(parquet, "train", CFG)
    table = pq.read_table(parquet).to_pydict()
    assert raw.sequence_id == SCENARIO_ID and raw.city == "austin"
    assert len(raw.track_ids) == 58 and raw.track_ids[:2] == (FOCAL, "AV")
    assert raw.track_kind[:2].tolist() == [AgentKind.AGENT, AgentKind.AV]
    assert (raw.track_kind[2:] == AgentKind.OTHERS).all()
    # OTHERS: ascending first timestep, ties in file order.
    first_step: dict[str, int] = {}
    first_row: dict[str, int] = {}
    for i, (t, s) in enumerate(zip(table["track_id"], table["timestep"], strict=True)):
        first_step[t] = min(first_step.get(t, s), s)
        first_row.setdefault(t, i)
    others = list(raw.track_ids[2:])
    assert others == sorted(others, key=lambda t: (first_step[t], first_row[t]))
    # Rows: grouped by track, ascending frames; the focal track has all 110.
    off = raw.track_offsets
    assert off[-1] == len(table["track_id"]) == raw.city_xy.shape[0]
    assert np.array_equal(raw.frame[off[0] : off[1]], np.arange(110))
    for k in range(len(raw.track_ids)):
        assert np.all(np.diff(raw.frame[off[k] : off[k + 1]]) > 0)
    assert np.allclose(raw.frame_time_s, np.arange(110) * 0.1, atol=1e-9)
    assert raw.start_timestamp_s == pytest.approx(table["start_timestamp"][0] * 1e-9)
    types, cats = raw.track_labels()
    assert types[0] == ObjectType.VEHICLE and cats[0] == TrackCategory.FOCAL_TRACK
    assert cats[1] == TrackCategory.UNSCORED_TRACK
    labels = dict(zip(table["track_id"], table["object_type"], strict=True))
    assert [ObjectType(t).name.lower() for t in types] == [labels[t] for t in raw.track_ids]


def test_scene_invariants(parquet: Path, scene) -> None:  # type: ignore[no-untyped-def]
    raw = read_scenario(parquet, "val", CFG)
    agent = scene.agent_points(0)
    assert agent.shape == (50, 2) and scene.obs_time_s.shape == (50,)
    assert np.allclose(agent[49], 0.0, atol=1e-5)  # origin at frame 49
    d = agent[-2] + agent[-1] - agent[-6] - agent[-5]
    assert abs(d[0]) < 1e-4 * np.linalg.norm(d) + 1e-6 and d[1] > 0  # heading +y
    assert scene.future_xy.shape == (60, 2)
    focal_city = raw.city_xy[: raw.track_offsets[1]]
    assert np.abs(scene.to_city(agent) - focal_city[:50]).max() < 1e-5
    assert np.abs(scene.to_city(scene.future_xy) - focal_city[50:]).max() < 1e-5
    assert scene.agent_track_id[:2] == (FOCAL, "AV")
    # Tracks with < 2 observed points are dropped (those that appear after timestep 48).
    observed = np.bincount(
        np.repeat(np.arange(58), np.diff(raw.track_offsets))[raw.frame < 50], minlength=58
    )
    assert scene.agent_track_id == tuple(
        t for t, n in zip(raw.track_ids, observed, strict=True) if n >= 2
    )
    types, cats = raw.track_labels()
    kept = [raw.track_ids.index(t) for t in scene.agent_track_id]
    assert np.array_equal(scene.agent_object_type, types[kept])
    assert np.array_equal(scene.agent_category, cats[kept])
    assert np.all(np.diff(scene.lane_id) > 0)
    assert (np.diff(scene.lane_offsets) == CFG.max_lane_points).all()
    assert (scene.lane_turn == TurnDirection.NONE).all() and (
        scene.lane_traffic_control == -1
    ).all()
    assert set(scene.lane_intersection.tolist()) == {-1, 1}


def test_av1_scenes_get_the_documented_default_labels(tiny_root: Path, tiny_maps: Path) -> None:
    s = get_format("av1").read_scene(
        tiny_root / "train" / "data" / "101.csv",
        "train",
        SceneConfig(),
        MapStore.from_dir(tiny_maps),
    )
    assert (s.agent_object_type == ObjectType.UNKNOWN).all()
    want = [TrackCategory.FOCAL_TRACK] + [TrackCategory.UNSCORED_TRACK] * (s.num_agents - 1)
    assert s.agent_category.tolist() == want


def test_test_split_has_only_the_observed_window(parquet: Path, tmp_path: Path) -> None:
    table = pq.read_table(parquet)
    obs = table.filter(pc.less(table["timestep"], 50))
    start = obs["start_timestamp"].to_numpy()
    for n in (110, 50):  # num_timestamps as released (110) or cut to the observed window
        t = _set("num_timestamps", lambda v, n=n: np.full(v.size, n, np.int64))(obs)
        t = _set("end_timestamp", lambda v, n=n: start + (n - 1) * 1e8)(t)
        path = tmp_path / f"scenario_{SCENARIO_ID}.parquet"
        pq.write_table(t, path)
        raw = read_scenario(path, "test", CFG)
        assert raw.frame.max() == 49 and raw.frame_time_s.shape == (50,)
    with pytest.raises(SequenceError, match="num_timestamps 50; expected 110"):
        read_scenario(path, "val", CFG)


# ----------------------------------------------------------------------------- bad inputs

Edit = Callable[[pa.Table], pa.Table]


def _set(name: str, fn: Callable[[np.ndarray], np.ndarray]) -> Edit:
    def edit(t: pa.Table) -> pa.Table:
        values = t[name].to_numpy(zero_copy_only=False).copy()
        return t.set_column(t.schema.get_field_index(name), name, pa.array(fn(values)))

    return edit


def _at(i: int, value: object) -> Callable[[np.ndarray], np.ndarray]:
    def fn(v: np.ndarray) -> np.ndarray:
        v[i] = value
        return v

    return fn


def _focal_row(t: pa.Table, step: int) -> int:
    ids, steps = t["track_id"].to_pylist(), t["timestep"].to_pylist()
    return next(
        i for i, (a, s) in enumerate(zip(ids, steps, strict=True)) if a == FOCAL and s == step
    )


BAD: list[tuple[str, Edit, type[Exception], str, str | None]] = [
    ("missing-column", lambda t: t.drop_columns(["focal_track_id"]), ScenarioFormatError,
     "missing columns ['focal_track_id']", "focal_track_id"),
    ("wrong-type", lambda t: t.set_column(t.schema.get_field_index("timestep"), "timestep",
                                          pc.cast(t["timestep"], pa.string())),
     ScenarioFormatError, "expected an integer column", "timestep"),
    ("null", _set("position_y", lambda v: pa.array(v, mask=np.arange(v.size) == 7)), ScenarioFormatError,
     "null value", "position_y"),
    ("nan", _set("position_x", _at(3, np.nan)), ScenarioFormatError, "not finite", "position_x"),
    ("no-focal", _set("focal_track_id", lambda v: np.full(v.size, "nope", object)), SequenceError,
     "focal track 'nope' has no rows", "focal_track_id"),
    ("focal-gap", lambda t: t.filter(pa.array(np.arange(t.num_rows) != _focal_row(t, 10))),
     SequenceError, "no row at timestep(s) [10]", "focal_track_id"),
    ("num-timestamps", _set("num_timestamps", lambda v: np.full(v.size, 100)), SequenceError,
     "num_timestamps 100; expected 110", "num_timestamps"),
    ("observed-flag", _set("observed", _at(0, False)), SequenceError, "observed=False at timestep 0",
     "observed"),
    ("city", _set("city", lambda v: np.full(v.size, "paris", object)), SequenceError,
     "city 'paris'", "city"),
    ("object-type", _set("object_type", _at(5, "alien")), SequenceError,
     "unknown object_type 'alien'", "object_type"),
    ("mixed-type", _set("object_type", _at(0, "bus")), SequenceError, "changes object_type",
     "object_type"),
    ("no-av", lambda t: t.filter(pc.not_equal(t["track_id"], "AV")), SequenceError,
     "track 'AV' has no rows", "track_id"),
    ("duplicate", lambda t: pa.concat_tables([t, t.slice(0, 1)]), SequenceError, "duplicate row",
     "track_id"),
    ("timestamps", _set("end_timestamp", lambda v: v + 1e9), SequenceError, "expected 10.9 s",
     "end_timestamp"),
    ("scenario-id", _set("scenario_id", lambda v: np.full(v.size, "other", object)), SequenceError,
     "expected '0a1e6f0a", "scenario_id"),
]  # fmt: skip


@pytest.mark.parametrize(("edit", "error", "message", "field"), [b[1:] for b in BAD],
                         ids=[b[0] for b in BAD])  # fmt: skip
def test_bad_scenarios_raise_typed_errors(
    parquet: Path, tmp_path: Path, edit: Edit, error: type[Exception], message: str, field: str
) -> None:
    path = tmp_path / f"scenario_{SCENARIO_ID}.parquet"
    pq.write_table(edit(pq.read_table(parquet)), path)
    with pytest.raises(error) as info:
        read_scenario(path, "train", CFG)
    assert message in str(info.value) and str(path) in str(info.value)
    assert info.value.field == field  # type: ignore[attr-defined]


# ----------------------------------------------------------------------------- map


def test_map_reader(map_json: Path) -> None:
    doc = json.loads(map_json.read_text())
    m = read_map(map_json, "austin", 10)
    t = m.lanes
    segs = doc["lane_segments"]
    assert len(t) == len(segs) == 71 and np.all(np.diff(t.lane_id) > 0)
    assert np.array_equal(np.diff(t.centerline_offsets), np.full(71, 10))
    assert (t.turn_direction == TurnDirection.NONE).all() and not t.has_traffic_control.any()
    for k, lane_id in enumerate(t.lane_id.tolist()):
        seg = segs[str(lane_id)]
        assert t.is_intersection[k] == seg["is_intersection"]
        assert m.lane_type[k] == seg["lane_type"]
        assert t.l_neighbor[k] == (seg["left_neighbor_id"] or -1)
        assert t.r_neighbor[k] == (seg["right_neighbor_id"] or -1)
        preds = t.predecessors[t.predecessor_offsets[k] : t.predecessor_offsets[k + 1]]
        succs = t.successors[t.successor_offsets[k] : t.successor_offsets[k + 1]]
        assert preds.tolist() == seg["predecessors"] and succs.tolist() == seg["successors"]
        # Our centerline (mean of the resampled boundaries) lies on the released one.
        released = shapely.LineString([(p["x"], p["y"]) for p in seg["centerline"]])
        ours = t.centerline_xy[t.centerline_offsets[k] : t.centerline_offsets[k + 1]]
        assert shapely.distance(released, shapely.points(ours)).max() < 0.25, lane_id
        left = np.array([(p["x"], p["y"]) for p in seg["left_lane_boundary"]])
        right = np.array([(p["x"], p["y"]) for p in seg["right_lane_boundary"]])
        assert np.allclose(ours[0], (left[0] + right[0]) / 2)
        assert np.allclose(ours[-1], (left[-1] + right[-1]) / 2)
    assert m.crossing_edges.shape == (6, 2, 2, 2)
    assert m.area_offsets.shape == (3,) and m.area_xy.shape[0] == m.area_offsets[-1]
    assert map_file_for(map_json.parent / f"scenario_{SCENARIO_ID}.parquet") == map_json


@pytest.mark.parametrize(
    "polylines",
    [
        [np.array([[0.0, 0.0], [10.0, 0.0]])],
        [
            np.array([[0.0, 0.0], [3.0, 4.0], [3.0, 4.0], [3.0, 10.0]]),
            np.array([[1e4, -1e4], [1e4, -1e4]]),
        ],
        [
            np.cumsum(np.random.default_rng(k).normal(0, 3, (2 + k, 2)), 0) + 1e3 * k
            for k in range(30)
        ],
    ],
    ids=["segment", "repeated-and-zero-length", "random"],
)
def test_batched_resampling_equals_per_polyline(polylines: list[np.ndarray]) -> None:
    got = resample_polylines(polylines, 10)
    want = np.stack([resample_polyline(q, 10) for q in polylines])
    assert got.shape == (len(polylines), 10, 2) and np.abs(got - want).max() < 1e-9


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda text: text[: len(text) // 2], "malformed JSON at line"),
        (lambda text: json.dumps({"drivable_areas": {}}), "lane_segments is NoneType"),
        (lambda text: json.dumps({"lane_segments": {}}), "no lane_segments"),
        (lambda text: _edit_lane(text, "left_lane_boundary", [{"x": 0.0, "y": 0.0, "z": 0.0}]),
         "left_lane_boundary has 1 point(s)"),
        (lambda text: _edit_lane(text, "is_intersection", "yes"), "is_intersection='yes'"),
        (lambda text: _edit_lane(text, "left_neighbor_id", "x"), "left_neighbor_id='x'"),
    ],
    ids=["truncated", "no-lanes-key", "no-lanes", "short-boundary", "bool", "neighbour"],
)  # fmt: skip
def test_bad_maps_raise_map_errors(
    map_json: Path, tmp_path: Path, edit: Callable[[str], str], message: str
) -> None:
    path = tmp_path / map_json.name
    path.write_text(edit(map_json.read_text()))
    with pytest.raises(MapError) as info:
        read_map(path, "austin")
    assert message in str(info.value) and str(path) in str(info.value)


def _edit_lane(text: str, key: str, value: object) -> str:
    doc = json.loads(text)
    first = next(iter(doc["lane_segments"].values()))
    first[key] = value
    return json.dumps(doc)


# ----------------------------------------------------------------------------- formats, config


def test_detect_format(av2_dir: Path, tiny_root: Path, tmp_path: Path) -> None:
    copy_scenario(av2_dir, tmp_path / "raw" / "val")
    assert detect_format(tmp_path / "raw") == "av2"
    assert detect_format(tiny_root) == "av1"
    with pytest.raises(ConfigError, match="cannot detect"):
        detect_format(tmp_path / "raw" / "val")


def test_format_is_config_and_enters_the_version_id() -> None:
    hashes = {"train/x": "0" * 64}
    code = mf.code_version()
    a = mf.version_id(hashes, CacheConfig(), 1, code)
    b = mf.version_id(hashes, CacheConfig(format="av2", scene=CFG), 1, code)
    c = mf.version_id(hashes, CacheConfig(format="av2"), 1, code)
    assert len({a, b, c}) == 3
    with pytest.raises(ConfigError, match="format 'av3'"):
        CacheConfig(format="av3")


def test_cli_config_defaults_to_av2_horizons_unless_the_file_says(tmp_path: Path) -> None:
    cfg = load_config(None, None, None, "av2")
    assert cfg.format == "av2" and cfg.scene == CFG
    path = tmp_path / "c.json"
    path.write_text(json.dumps({"scene": {"future_steps": 30}}))
    cfg = load_config(path, None, None, "av2")
    assert (cfg.scene.obs_steps, cfg.scene.future_steps, cfg.scene.cities) == (50, 30, AV2_CITIES)
    assert load_config(None, None, None, "av1") == CacheConfig()
    path.write_text(json.dumps({"format": "av2"}))
    assert load_config(path, None, None, "auto").scene == CFG


def test_cli_av1_needs_maps(tiny_root: Path, tmp_path: Path) -> None:
    r = CliRunner().invoke(
        prep_app, ["build-cache", str(tiny_root), "--out", str(tmp_path / "c"), "--format", "av1"]
    )
    assert r.exit_code == 2 and "--maps" in r.output, r.output


# ----------------------------------------------------------------------------- cache, model


@pytest.fixture(scope="module")
def av2_cache(av2_dir: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The sample as a train and a val scene, built with `ftgn-prep build-cache --format av2`."""
    base = tmp_path_factory.mktemp("av2")
    for split in ("train", "val"):
        copy_scenario(av2_dir, base / "raw" / split)
    out = base / "cache"
    args = ["build-cache", str(base / "raw"), "--out", str(out), "--format", "av2"]
    r = CliRunner().invoke(prep_app, [*args, "--workers", "1"])
    assert r.exit_code == 0, r.output
    return out


def test_cache_builds_verifies_and_round_trips(av2_cache: Path, scene) -> None:  # type: ignore[no-untyped-def]
    assert verify_cache(av2_cache) == []
    r = CliRunner().invoke(prep_app, ["verify", str(av2_cache)])
    assert r.exit_code == 0 and "2 scenes" in r.output, r.output
    manifest = mf.read_manifest(mf.resolve_version(av2_cache))
    assert manifest["format"] == "av2" and manifest["inputs"]["maps"] == {}
    assert manifest["config"]["scene"]["obs_steps"] == 50
    assert manifest["splits"]["val"]["cities"] == {"austin": 1}
    cached = open_cache(av2_cache, "val").scene(0)
    assert cached.equals(scene)
    assert cached.agent_object_type.dtype == np.int8


def test_render(av2_cache: Path, tmp_path: Path) -> None:
    s = open_cache(av2_cache, "val").scene(0)
    out = render_scene(s, tmp_path / "av2.png", title="AV2 sample")
    assert out.stat().st_size > MIN_PNG_BYTES
    r = CliRunner().invoke(
        prep_app,
        ["render", str(av2_cache), "--scene", SCENARIO_ID, "--out", str(tmp_path / "b.png")],
    )
    assert r.exit_code == 0 and (tmp_path / "b.png").stat().st_size > MIN_PNG_BYTES, r.output


@pytest.mark.slow  # trains, then predicts and evaluates
def test_model_with_av2_horizons_trains_and_predicts(av2_cache: Path, tmp_path: Path) -> None:
    torch.manual_seed(0)
    mc = ModelConfig(obs_steps=50, future_steps=60, hidden=32)
    assert mc.max_vectors == 49 and mc.num_time_steps == 25
    tc = TrainConfig(epochs=3, batch_size=1, max_steps=3, num_workers=0, log_every=1, val_every=1,
                     threads=1, augment=False)  # fmt: skip
    result = train(cache_root=av2_cache, split="train", val_split="val", run_dir=tmp_path / "run",
                   model_config=mc, train_config=tc)  # fmt: skip
    assert result.step == 3 and result.history
    model = model_from_checkpoint(load_checkpoint(tmp_path / "run" / "last.pt"))
    val = open_cache(av2_cache, "val")
    (p,) = list(predict(model, val, batch_size=1))
    assert p.trajectories.shape == (1, 6, 60, 2) and p.ground_truth is not None
    assert np.isclose(p.probabilities.sum(), 1.0)
    per_scene = batch_metrics(p.trajectories, p.ground_truth, p.probabilities, max_guesses=6,
                              horizon=60, miss_threshold_m=2.0)  # fmt: skip
    metrics = evaluate(model, val, batch_size=1)
    assert metrics["minFDE"] == pytest.approx(float(per_scene["minFDE"][0]))
    assert all(np.isfinite(v) for v in metrics.values())
    # FDE is taken at the 60th step: the city-frame ground truth ends at the focal track's end.
    s = val.scene(0)
    assert np.allclose(p.ground_truth[0, -1], s.to_city(s.future_xy[-1]))
