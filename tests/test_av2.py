"""Argoverse 2 scenario reader on the real sample (``av2_sample.py``): track order, scene
invariants, test split, and a table of bad scenarios."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import cast

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq
import pytest
from av2_sample import FOCAL, SCENARIO_ID, sample_dir

from ftgn.errors import ScenarioFormatError, SequenceError
from ftgn.pipeline.av2.scenario import read_scenario
from ftgn.pipeline.cache.store.shard_layout import SHARD_SCHEMA
from ftgn.pipeline.config import (
    AV2_CITIES,
    AV2_FUTURE_STEPS,
    AV2_OBS_STEPS,
    FRAME_RATE_HZ,
    SceneConfig,
    av2_scene_config,
)
from ftgn.pipeline.format_registry import get_format
from ftgn.pipeline.records import (
    AgentKind,
    ObjectType,
    SceneRecord,
    TrackCategory,
    TurnDirection,
)
from ftgn.schemas import load_schema

CFG = av2_scene_config()
Column = Callable[[np.ndarray], np.ndarray]  # a column's new values from its old ones


@pytest.fixture(scope="session")
def av2_dir(shared_data: Path) -> Path:
    return sample_dir(shared_data)


@pytest.fixture(scope="session")
def parquet(av2_dir: Path) -> Path:
    return av2_dir / f"scenario_{SCENARIO_ID}.parquet"


@pytest.fixture(scope="module")
def scene(av2_dir: Path) -> SceneRecord:
    fmt = get_format("av2")
    return fmt.read_scene(
        av2_dir / f"scenario_{SCENARIO_ID}.parquet", "val", CFG, fmt.open_maps({})
    )


# ----------------------------------------------------------------------------- reader


def test_enum_tables_match_the_schema() -> None:
    enums = SHARD_SCHEMA["enums"]
    assert enums["object_type"] == {t.name.lower(): int(t) for t in ObjectType}
    assert enums["track_category"] == {c.name: int(c) for c in TrackCategory}
    assert enums["city"]["MIA"] == 0 and enums["city"]["PIT"] == 1
    assert set(AV2_CITIES) <= set(enums["city"])


def test_schema_file_documents_the_format_constants() -> None:
    schema = load_schema("av2_scenario")
    steps = {"observed": AV2_OBS_STEPS, "future": AV2_FUTURE_STEPS, "frame_rate_hz": FRAME_RATE_HZ}
    assert schema["steps"] == steps
    city = next(c for c in schema["columns"] if c["name"] == "city")
    assert tuple(city["enum"]) == AV2_CITIES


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


def test_scene_invariants(parquet: Path, scene: SceneRecord) -> None:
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
    av1 = get_format("av1")
    s = av1.read_scene(
        tiny_root / "train" / "data" / "101.csv",
        "train",
        SceneConfig(),
        av1.open_maps(av1.map_files(tiny_maps)),
    )
    assert (s.agent_object_type == ObjectType.UNKNOWN).all()
    want = [TrackCategory.FOCAL_TRACK] + [TrackCategory.UNSCORED_TRACK] * (s.num_agents - 1)
    assert s.agent_category.tolist() == want


def test_test_split_has_only_the_observed_window(parquet: Path, tmp_path: Path) -> None:
    table = pq.read_table(parquet)
    obs = table.filter(pc.less(table["timestep"], 50))
    start = obs["start_timestamp"].to_numpy()
    for n in (110, 50):  # num_timestamps as released (110) or cut to the observed window
        t = _set("num_timestamps", cast(Column, lambda v, n=n: np.full(v.size, n, np.int64)))(obs)
        t = _set("end_timestamp", cast(Column, lambda v, n=n: start + (n - 1) * 1e8))(t)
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
