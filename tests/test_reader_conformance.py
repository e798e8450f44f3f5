"""One conformance suite that every input format passes (AV1 CSV and AV2 parquet readers).

Each case is a raw folder in its release layout: AV1 via the tiny fixtures and the synthetic
data set, AV2 via the real sample in ../shared/data (skipped when absent). The same checks run on
each: the reader's track order, the scene invariants (origin and heading, inverse transform,
agent order, lanes, edges against the brute-force rule), raw → cache → scene equals the
in-memory build, and bad inputs (empty, truncated, missing a column) fail with the format's
typed error naming the file and are quarantined by build-cache. Row numbers in messages follow
one rule: data rows count from 1 in file order.
"""

from __future__ import annotations

import shutil
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from conformance_cases import Case, make_case
from scene_checks import check_edges

from ftgn.errors import ConfigError, FtgnError, InputError, MapError
from ftgn.pipeline.cache.builder.driver import BuildReport, build_cache
from ftgn.pipeline.cache.read.split_reader import open_cache
from ftgn.pipeline.cache.verify.check import verify_cache
from ftgn.pipeline.config import SceneConfig, format_scene_config
from ftgn.pipeline.format_registry import naming_file
from ftgn.pipeline.records import AgentKind, RawSequence, SceneRecord

MAX_INPUTS = 8
"""Inputs per case that the per-scene checks visit (the synthetic set has 40)."""


@pytest.fixture(scope="module", params=["av1-tiny", "av1-synth", "av2-real"])
def case(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> Case:
    return make_case(request.param, request, tmp_path_factory.mktemp(request.param))


@pytest.fixture(scope="module")
def scenes(case: Case) -> list[tuple[str, Path, RawSequence, SceneRecord]]:
    maps = case.city_maps()
    out = []
    for split, path in case.inputs()[:MAX_INPUTS]:
        raw = case.read_raw(path, split, case.scene)
        out.append((split, path, raw, case.fmt.read_scene(path, split, case.scene, maps)))
    return out


# ----------------------------------------------------------------------------- invariants


def test_reader_orders_tracks_agent_av_others(
    case: Case, scenes: list[tuple[str, Path, RawSequence, SceneRecord]]
) -> None:
    for split, _, raw, _ in scenes:
        cfg = case.scene.for_split(split)
        assert raw.track_kind[0] == AgentKind.AGENT and raw.track_kind[1] == AgentKind.AV
        assert (raw.track_kind[2:] == AgentKind.OTHERS).all()
        assert raw.frame_time_s.shape == (cfg.total_steps,) and raw.frame_time_s[0] == 0.0
        off = raw.track_offsets
        assert np.array_equal(raw.frame[off[0] : off[1]], np.arange(cfg.total_steps))
        for k in range(len(raw.track_ids)):
            assert np.all(np.diff(raw.frame[off[k] : off[k + 1]]) > 0)
        types, cats = raw.track_labels()
        assert types.shape == cats.shape == (len(raw.track_ids),)


def test_agent_at_origin_heading_plus_y(
    case: Case, scenes: list[tuple[str, Path, RawSequence, SceneRecord]]
) -> None:
    for split, _, _, s in scenes:
        cfg = case.scene.for_split(split)
        agent = s.agent_points(0).astype(np.float64)
        assert agent.shape == (cfg.obs_steps, 2) and s.obs_time_s.shape == (cfg.obs_steps,)
        assert np.allclose(agent[-1], 0.0, atol=1e-5)
        h = cfg.heading_points
        d = (agent[-2] + agent[-1] - agent[-h] - agent[-h + 1]) / (h - 2)
        if np.linalg.norm(d) > 1e-3:  # a standing AGENT has no heading
            assert abs(d[0]) < 1e-4 * np.linalg.norm(d) + 1e-6 and d[1] > 0, s.scene_id
        assert s.future_xy.shape == (cfg.future_steps, 2)


def test_inverse_transform_recovers_city_after_float32(
    case: Case, scenes: list[tuple[str, Path, RawSequence, SceneRecord]]
) -> None:
    for split, _, raw, s in scenes:
        cfg = case.scene.for_split(split)
        agent_city = raw.city_xy[raw.track_offsets[0] : raw.track_offsets[1]]
        assert np.abs(s.to_city(s.agent_points(0)) - agent_city[: cfg.obs_steps]).max() <= 1e-5
        if cfg.future_steps:
            assert np.abs(s.to_city(s.future_xy) - agent_city[cfg.obs_steps :]).max() <= 1e-5
        # Every kept agent point maps back to its raw row.
        kept = {t: k for k, t in enumerate(raw.track_ids)}
        for a, tid in enumerate(s.agent_track_id):
            k = kept[tid]
            rows = raw.city_xy[raw.track_offsets[k] : raw.track_offsets[k + 1]]
            frames = raw.frame[raw.track_offsets[k] : raw.track_offsets[k + 1]]
            pts = s.agent_points(a)
            assert np.abs(s.to_city(pts) - rows[frames < cfg.obs_steps]).max() <= 1e-5


def test_agents_in_reader_order_with_two_observed_points(
    case: Case, scenes: list[tuple[str, Path, RawSequence, SceneRecord]]
) -> None:
    for split, _, raw, s in scenes:
        obs = case.scene.for_split(split).obs_steps
        n_obs = np.bincount(
            np.repeat(np.arange(len(raw.track_ids)), np.diff(raw.track_offsets))[raw.frame < obs],
            minlength=len(raw.track_ids),
        )
        assert s.agent_track_id == tuple(
            t for t, n in zip(raw.track_ids, n_obs, strict=True) if n >= 2
        )
        assert s.agent_kind[0] == AgentKind.AGENT and np.all(np.diff(s.agent_kind) >= 0)
        assert (np.diff(s.agent_offsets) >= 2).all()
        assert s.agent_object_type.shape == s.agent_category.shape == (s.num_agents,)


def test_lanes_sorted_with_bounded_points(
    case: Case, scenes: list[tuple[str, Path, RawSequence, SceneRecord]]
) -> None:
    for _, _, _, s in scenes:
        assert s.num_lanes > 0 and np.all(np.diff(s.lane_id) > 0)
        counts = np.diff(s.lane_offsets)
        assert counts.min() >= 2 and counts.max() <= case.scene.max_lane_points
        assert np.isfinite(s.lane_xy).all()
        assert set(s.lane_turn.tolist()) <= {-1, 0, 1}
        assert set(s.lane_intersection.tolist()) | set(s.lane_traffic_control.tolist()) <= {-1, 1}


def test_edges_match_brute_force(
    case: Case, scenes: list[tuple[str, Path, RawSequence, SceneRecord]]
) -> None:
    assert case.scene.edge_distance_m == SceneConfig().edge_distance_m  # check_edges' threshold
    for _, _, _, s in scenes[:3]:
        check_edges(s)


# ----------------------------------------------------------------------------- round trip


@pytest.mark.slow  # builds a cache per reader
def test_raw_to_cache_to_scene_equals_in_memory(case: Case, tmp_path: Path) -> None:
    report = build_cache(case.raw, case.maps, tmp_path / "c", workers=1, config=case.cache_config)
    assert verify_cache(report.version_root) == [] and not report.quarantined
    maps = case.city_maps()
    inputs = case.inputs()
    for split in sorted({s for s, _ in inputs}):
        cache = open_cache(report.version_root, split)
        paths = [p for s, p in inputs if s == split]
        assert len(cache) == len(paths)
        for i, path in enumerate(paths[:MAX_INPUTS]):
            ref = case.fmt.read_scene(path, split, case.scene, maps)
            assert cache.scene(i).equals(ref), (split, path.name)


# ----------------------------------------------------------------------------- bad inputs


def _good_bytes(case: Case) -> bytes:
    return case.inputs()[0][1].read_bytes()


BAD: dict[str, Callable[[Case], bytes]] = {
    "empty": lambda case: b"",
    "truncated": lambda case: _good_bytes(case)[: len(_good_bytes(case)) // 2],
    "missing-column": lambda case: case.drop_column(_good_bytes(case)),
}


@pytest.mark.parametrize("kind", list(BAD))
def test_bad_input_gives_typed_error_naming_the_file(case: Case, kind: str, tmp_path: Path) -> None:
    raw = tmp_path / "raw"
    raw.mkdir()
    (raw / "train").mkdir()
    if case.format == "av2":  # the AV2 helper copies a good map from the train folder
        shutil.copytree(case.raw / "train", raw / "train", dirs_exist_ok=True)
    else:
        (raw / "train" / "data").mkdir()
    path = case.add_input(raw, f"bad-{kind}", BAD[kind](case))
    with pytest.raises(InputError) as info:
        case.fmt.read_scene(path, "train", case.scene, case.city_maps())
    assert str(path) in str(info.value) and info.value.path == str(path)
    if kind != "truncated":  # a cut CSV may still parse, and then fail on its steps
        assert isinstance(info.value, case.format_error), type(info.value)


@pytest.mark.parametrize("index", [0, 4])
def test_rows_count_from_one_in_file_order(case: Case, index: int, tmp_path: Path) -> None:
    path = tmp_path / case.inputs()[0][1].name  # its own name: AV2 checks the id in it
    path.write_bytes(case.poison_x(_good_bytes(case), index))
    with pytest.raises(case.format_error) as info:
        case.read_raw(path, "train", case.scene)
    assert info.value.row == index + 1 and info.value.path == str(path)
    assert f"row {index + 1}," in str(info.value) and "not finite" in str(info.value)
    if case.format == "av1":  # a CSV's row N is its file line N + 1 (the header is line 1)
        assert f"(line {index + 2})" in str(info.value)


RELEASE_STEPS = {"av1": (20, 30), "av2": (50, 60)}
"""Observed and future steps at 10 Hz as the releases define them: 2 s + 3 s, 5 s + 6 s."""


def test_default_scene_config_is_the_format_constants(case: Case) -> None:
    fmt = case.fmt
    assert fmt.default_scene_config() == case.scene == format_scene_config(fmt.name)
    got = (case.scene.obs_steps, case.scene.future_steps, case.scene.frame_rate_hz)
    assert got == (*RELEASE_STEPS[fmt.name], 10.0)


def test_naming_file_names_only_errors_without_a_path(tmp_path: Path) -> None:
    path = tmp_path / "7.csv"
    with pytest.raises(MapError) as info, naming_file(path):
        raise MapError("no map for the city", field="CITY_NAME")
    assert (info.value.path, info.value.field) == (str(path), "CITY_NAME")
    assert str(info.value).startswith(f"{path}, field 'CITY_NAME': no map for the city")
    own = tmp_path / "map.xml"
    with pytest.raises(MapError) as info, naming_file(path):
        raise MapError("broken map", path=own, row=3)
    assert (info.value.path, info.value.row) == (str(own), 3)


def test_inputs_are_read_before_their_maps_are_looked_for(case: Case, tmp_path: Path) -> None:
    split, good = case.inputs()[0]
    lone = tmp_path / "elsewhere" / good.name  # no map_files folder above, no local map beside
    lone.parent.mkdir()
    shutil.copyfile(good, lone)
    maps = case.fmt.maps_for_input(lone, None)  # looks for nothing yet
    raw = case.fmt.read_raw(lone, split, case.scene)
    with pytest.raises(FtgnError) as info:
        case.fmt.build_scene(raw, lone, split, case.scene, maps)
    assert isinstance(info.value, (ConfigError, MapError)), type(info.value)
    if isinstance(info.value, MapError):  # AV2: the scenario's own map is missing
        assert info.value.path is not None and str(lone.parent) in str(info.value)


# The raw folder, the bad input of each kind, the report of its build.
Quarantined = tuple[Path, dict[str, Path], BuildReport]


@pytest.fixture(scope="module")
def quarantined(case: Case, tmp_path_factory: pytest.TempPathFactory) -> Quarantined:
    """A copy of the case's raw folder plus one bad input of each kind, built."""
    root = tmp_path_factory.mktemp(f"{case.name}-bad")
    raw = root / "raw"
    shutil.copytree(case.raw, raw, ignore=shutil.ignore_patterns("val", "test*"),
                    copy_function=shutil.copyfile)  # fmt: skip
    bad = {kind: case.add_input(raw, f"bad-{kind}", make(case)) for kind, make in BAD.items()}
    report = build_cache(raw, raw / "map_files" if case.maps else None, root / "c",
                         splits=["train"], workers=1, config=case.cache_config)  # fmt: skip
    return raw, bad, report


@pytest.mark.slow  # builds a cache per reader
def test_build_cache_quarantines_bad_inputs_and_keeps_the_rest(
    case: Case, quarantined: Quarantined
) -> None:
    raw, bad, report = quarantined
    got = {q["file"]: q for q in report.quarantined}
    assert sorted(got) == sorted(p.relative_to(raw).as_posix() for p in bad.values())
    for kind, path in bad.items():
        q = got[path.relative_to(raw).as_posix()]
        assert path.name in q["reason"] and q["split"] == "train"
        if kind != "truncated":
            assert q["kind"] == case.format_error.__name__
    assert verify_cache(report.version_root) == []
    cache = open_cache(report.version_root, "train")
    good = [p for s, p in case.inputs() if s == "train"]
    assert len(cache) == len(good)
    maps = case.city_maps()
    for i in range(min(len(cache), MAX_INPUTS)):  # good inputs keep their order
        assert cache.scene(i).equals(case.fmt.read_scene(good[i], "train", case.scene, maps))
