"""The synthetic Argoverse 1 generator writes release-shaped, valid and plausible data."""

from __future__ import annotations

import math
import re
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any, TypedDict

import numpy as np
import numpy.typing as npt
import pytest

from ftgn.errors import ConfigError
from ftgn.pipeline.av1.synth import (
    HEADER,
    SynthConfig,
    SynthSummary,
    city_maps,
    map_xml,
    scene_text,
    sequence_ids,
    write_dataset,
)
from ftgn.pipeline.av1.synth_roads import build_city

CFG = SynthConfig(scenes=30, seed=7)
STEPS = {"train": 50, "val": 50, "test_obs": 20}
MAP_NAMES = {
    "MIA": "pruned_argoverse_MIA_10316_vector_map.xml",
    "PIT": "pruned_argoverse_PIT_10314_vector_map.xml",
}
TRACK_ID = re.compile(r"^[0-9a-f]{8}-[0-9a-f]{4}-[0-9a-f]{4}-[0-9a-f]{4}-[0-9a-f]{12}$")
WAY_HEAD = ["has_traffic_control", "turn_direction", "is_intersection"]
WAY_HEAD += ["l_neighbor_id", "r_neighbor_id"]


class Lane(TypedDict):
    """One way of a map file, as the test reads it back."""

    tags: dict[str, str]
    pred: list[int]
    succ: list[int]
    xy: npt.NDArray[np.float64]


@pytest.fixture(scope="module")
def dataset(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, SynthSummary, list[int]]:
    out = tmp_path_factory.mktemp("synth")
    calls: list[int] = []
    summary = write_dataset(out, CFG, progress=calls.append)
    return out, summary, calls


Rows = list[tuple[str, str, str, float, float, str]]


def read_rows(path: Path) -> Rows:
    lines = path.read_text(encoding="ascii").splitlines()
    assert lines[0] + "\n" == HEADER
    rows = []
    for line in lines[1:]:
        ts, tid, kind, x, y, city = line.split(",")
        rows.append((ts, tid, kind, float(x), float(y), city))
    return rows


def sequence_problems(rows: Rows, steps: int) -> list[str]:
    """What the pipeline's validation would reject in one file (empty when valid)."""
    problems = []
    stamps = sorted({float(r[0]) for r in rows})
    if [float(r[0]) for r in rows] != sorted(float(r[0]) for r in rows):
        problems.append("rows not sorted by timestamp")
    if len(stamps) != steps:
        problems.append(f"{len(stamps)} timestamps")
    if np.any(np.abs(np.diff(stamps) - 0.1) > 0.03):
        problems.append("not 10 Hz")
    for kind in ("AGENT", "AV"):
        ids = {r[1] for r in rows if r[2] == kind}
        n = sum(r[2] == kind for r in rows)
        if len(ids) != 1 or n != steps:
            problems.append(f"{kind}: {len(ids)} tracks, {n} rows")
    if len({(r[1], r[0]) for r in rows}) != len(rows):
        problems.append("duplicate (TRACK_ID, TIMESTAMP)")
    if {r[5] for r in rows} - {"MIA", "PIT"} or len({r[5] for r in rows}) != 1:
        problems.append("city")
    if not all(math.isfinite(r[3]) and math.isfinite(r[4]) for r in rows):
        problems.append("non-finite coordinates")
    if {r[2] for r in rows} - {"AGENT", "AV", "OTHERS"}:
        problems.append("object type")
    return problems


def tracks(rows: Rows, kind: str) -> dict[str, np.ndarray]:
    out: dict[str, list[tuple[float, float]]] = {}
    for r in rows:
        if r[2] == kind:
            out.setdefault(r[1], []).append((r[3], r[4]))
    return {k: np.array(v) for k, v in out.items()}


def agent_xy(rows: Rows) -> np.ndarray:
    return next(iter(tracks(rows, "AGENT").values()))


def full_files(out: Path) -> list[Path]:
    return sorted((out / "train" / "data").glob("*.csv")) + sorted(
        (out / "val" / "data").glob("*.csv")
    )


def test_layout_and_summary(dataset: tuple[Path, SynthSummary, list[int]]) -> None:
    out, summary, calls = dataset
    assert sorted(p.name for p in (out / "map_files").iterdir()) == sorted(MAP_NAMES.values())
    assert summary.scenes_per_split == {"train": 24, "val": 3, "test_obs": 3}
    stems = []
    for split, n in summary.scenes_per_split.items():
        files = sorted((out / split / "data").iterdir())
        assert len(files) == n
        assert all(re.fullmatch(r"[1-9]\d*\.csv", f.name) for f in files)
        stems += [int(f.stem) for f in files]
    assert len(set(stems)) == CFG.scenes
    assert sum(calls) == CFG.scenes
    assert sum(summary.scenes_per_city.values()) == CFG.scenes
    assert set(summary.scenes_per_city) == {"MIA", "PIT"}
    assert summary.rows == sum(len(read_rows(p)) for p in out.rglob("*.csv"))


@pytest.mark.parametrize("split", list(STEPS))
def test_sequence_files_are_valid(
    dataset: tuple[Path, SynthSummary, list[int]], split: str
) -> None:
    out, _, _ = dataset
    for path in sorted((out / split / "data").glob("*.csv")):
        rows = read_rows(path)
        assert sequence_problems(rows, STEPS[split]) == [], path.name
        stamps = sorted({r[0] for r in rows}, key=float)
        assert float(stamps[0]) > 3e8  # absolute, as in the release
        assert np.all(np.abs(np.diff([float(s) for s in stamps]) - 0.1) < 0.005)
        assert np.mean([len(s.split(".")[1]) for s in stamps]) > 6  # shortest float repr
        assert all(TRACK_ID.match(r[1]) for r in rows)
        assert {r[1] for r in rows if r[2] == "AV"} == {"00000000-0000-0000-0000-000000000000"}
        x = np.array([r[3] for r in rows])
        y = np.array([r[4] for r in rows])
        assert x.min() > 100 and x.max() < 4000 and y.min() > 100 and y.max() < 4000


def test_deterministic_and_order_free(
    dataset: tuple[Path, SynthSummary, list[int]], tmp_path: Path
) -> None:
    out, _, _ = dataset
    write_dataset(tmp_path, CFG)
    first = {p.relative_to(out): p.read_bytes() for p in out.rglob("*") if p.is_file()}
    again = {p.relative_to(tmp_path): p.read_bytes() for p in tmp_path.rglob("*") if p.is_file()}
    assert first == again
    # a scene depends on (seed, index) only: not on the scene count nor on what came before
    ids = sequence_ids(CFG)
    for index in (5, 2):
        text = (out / "train" / "data" / f"{ids[index]}.csv").read_text(encoding="ascii")
        assert scene_text(SynthConfig(scenes=500, seed=7), index)[1] == text
    assert scene_text(SynthConfig(scenes=30, seed=8), 5)[1] != scene_text(CFG, 5)[1]


@pytest.mark.slow  # spawns two worker processes, each building both city maps
def test_the_same_bytes_for_any_worker_count(
    dataset: tuple[Path, SynthSummary, list[int]], tmp_path: Path
) -> None:
    out, summary, _ = dataset
    again = write_dataset(tmp_path, CFG, workers=2)
    first = {p.relative_to(out): p.read_bytes() for p in out.rglob("*") if p.is_file()}
    second = {p.relative_to(tmp_path): p.read_bytes() for p in tmp_path.rglob("*") if p.is_file()}
    assert first == second
    assert again.rows == summary.rows and again.scenes_per_city == summary.scenes_per_city


def test_test_split_is_the_observed_prefix() -> None:
    full = scene_text(CFG, 3)[1].splitlines()
    obs = scene_text(CFG, 3, steps=20)[1].splitlines()
    stamps = sorted({line.split(",")[0] for line in obs[1:]}, key=float)
    assert len(stamps) == 20
    assert obs == [full[0]] + [line for line in full[1:] if line.split(",")[0] in stamps]


@pytest.mark.parametrize("city", ["MIA", "PIT"])
def test_map_xml_structure(dataset: tuple[Path, SynthSummary, list[int]], city: str) -> None:
    out, summary, _ = dataset
    path = out / "map_files" / MAP_NAMES[city]
    assert path.stat().st_size < 5_000_000
    root = ET.parse(path).getroot()
    assert root.tag == "ArgoverseVectorMap"
    kinds = [child.tag for child in root]
    assert set(kinds) == {"node", "way"}
    assert kinds.index("way") == kinds.count("node")  # every node before the first way
    nodes = {
        n.attrib["id"]: (float(n.attrib["x"]), float(n.attrib["y"])) for n in root.iter("node")
    }
    lanes: dict[int, Lane] = {}
    for way in root.iter("way"):
        order = [(c.tag, c.attrib.get("k")) for c in way]
        head = [k for _, k in order[:5]]
        assert head == WAY_HEAD
        rest = [("nd" if tag == "nd" else k) for tag, k in order[5:]]
        rank: list[str | None] = ["nd", "predecessor", "successor"]
        assert rest == sorted(rest, key=rank.index)
        tags = {c.attrib["k"]: c.attrib["v"] for c in way if c.tag == "tag"}
        assert tags["has_traffic_control"] in ("True", "False")
        assert tags["is_intersection"] in ("True", "False")
        assert tags["turn_direction"] in ("NONE", "LEFT", "RIGHT")
        refs = [c.attrib["ref"] for c in way if c.tag == "nd"]
        assert 2 <= len(refs) <= 10 and all(r in nodes for r in refs)
        lane_id = int(way.attrib["lane_id"])
        assert lane_id > 1_000_000 and lane_id not in lanes
        lanes[lane_id] = {
            "tags": tags,
            "pred": [int(c.attrib["v"]) for c in way if c.attrib.get("k") == "predecessor"],
            "succ": [int(c.attrib["v"]) for c in way if c.attrib.get("k") == "successor"],
            "xy": np.array([nodes[r] for r in refs]),
        }
    assert len(lanes) == summary.lanes_per_city[city] > 1000
    for lid, lane in lanes.items():
        tags = lane["tags"]
        left, right = tags["l_neighbor_id"], tags["r_neighbor_id"]
        if left != "None":
            assert lanes[int(left)]["tags"]["r_neighbor_id"] == str(lid)
        if right != "None":
            assert lanes[int(right)]["tags"]["l_neighbor_id"] == str(lid)
        for s in lane["succ"]:
            assert lid in lanes[s]["pred"]
            assert np.allclose(lanes[s]["xy"][0], lane["xy"][-1])  # successors continue
        for p in lane["pred"]:
            assert lid in lanes[p]["succ"]
        if tags["turn_direction"] != "NONE":
            assert tags["is_intersection"] == "True"
    turns = [lane["tags"]["turn_direction"] for lane in lanes.values()]
    assert turns.count("LEFT") > 50 and turns.count("RIGHT") > 50
    controlled = [lane["tags"]["has_traffic_control"] == "True" for lane in lanes.values()]
    assert 0.02 < np.mean(controlled) < 0.5
    assert sum(lane["tags"]["l_neighbor_id"] != "None" for lane in lanes.values()) > 500


def test_city_network_is_deterministic() -> None:
    assert map_xml(build_city("PIT", CFG.map_seed)) == map_xml(city_maps(CFG)["PIT"])


def test_agent_behaviour_is_rich(dataset: tuple[Path, SynthSummary, list[int]]) -> None:
    out, _, _ = dataset
    mean_speeds: list[np.floating[Any]] = []
    turned: list[bool] = []
    for path in full_files(out):
        xy = agent_xy(read_rows(path))
        speed = np.hypot(*np.diff(xy, axis=0).T) / 0.1
        mean_speeds.append(np.mean(speed))
        a, b = xy[10] - xy[0], xy[49] - xy[39]
        if min(np.hypot(*a), np.hypot(*b)) > 2.0:
            cos = np.dot(a, b) / (np.hypot(*a) * np.hypot(*b))
            turned.append(math.degrees(math.acos(np.clip(cos, -1, 1))) > 30)
        else:
            turned.append(False)
    mean_speed = np.array(mean_speeds)
    assert np.mean(mean_speed > 1.5) > 0.7  # most AGENTs move
    assert mean_speed.max() > 9.0 and mean_speed.std() > 2.0
    assert np.mean(turned) >= 0.1  # some turn at intersections


def test_scenes_live_on_the_network(dataset: tuple[Path, SynthSummary, list[int]]) -> None:
    out, _, _ = dataset
    cities = city_maps(CFG)
    for path in full_files(out):
        rows = read_rows(path)
        city = cities[rows[0][5]]
        xy = agent_xy(rows)[19]
        near = city.lanes_near(xy, 50.0)
        assert 10 <= len(near) <= 200
        pts = np.concatenate([city.pts[k] for k in near])
        assert np.hypot(*(pts - xy).T).min() < 3.5


def test_others_come_and_go(dataset: tuple[Path, SynthSummary, list[int]]) -> None:
    out, _, _ = dataset
    late = early = short = total = 0
    for path in full_files(out):
        rows = read_rows(path)
        stamps = sorted({r[0] for r in rows}, key=float)
        seen: dict[str, list[str]] = {}
        for r in rows:
            if r[2] == "OTHERS":
                seen.setdefault(r[1], []).append(r[0])
        for ts in seen.values():
            total += 1
            late += ts[0] != stamps[0]
            early += ts[-1] != stamps[-1]
            short += len(ts) <= 5
    assert total > 10 * len(full_files(out))
    assert min(late, early, short) > 0.05 * total


@pytest.mark.parametrize(
    ("scenes", "counts"),
    [(0, (0, 0, 0)), (1, (1, 0, 0)), (3, (1, 1, 1)), (10, (8, 1, 1)), (1000, (800, 100, 100))],
)
def test_split_counts(scenes: int, counts: tuple[int, int, int]) -> None:
    got = SynthConfig(scenes=scenes).split_counts()
    assert (got["train"], got["val"], got["test_obs"]) == counts


@pytest.mark.parametrize(
    "kwargs",
    [{"split_fractions": (0.5, 0.1, 0.1)}, {"seed": -1}, {"scenes": -2}, {"obs_steps": 60}],
)
def test_bad_config(kwargs: dict[str, object]) -> None:
    with pytest.raises(ConfigError):
        SynthConfig(**kwargs)  # type: ignore[arg-type]
