"""AV2 lane attributes in the shard (schema v2): lane_type, is_intersection and the boundary mark
types of every lane node are stored, read back, checked, and old caches are refused by name."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from av2_reference import av2_module
from av2_sample import copy_scenario, sample_dir

from ftgn.errors import CacheError
from ftgn.pipeline.av2.map import map_file_for, read_map
from ftgn.pipeline.cache.builder.driver import build_cache
from ftgn.pipeline.cache.read.split_reader import open_cache
from ftgn.pipeline.cache.store import manifest as mf
from ftgn.pipeline.cache.store.shard_layout import SCHEMA_VERSION, SHARD_SCHEMA
from ftgn.pipeline.config import CacheConfig, av2_scene_config
from ftgn.pipeline.records import LaneMark, LaneType


def test_schema_v2_documents_the_lane_enums() -> None:
    assert SCHEMA_VERSION == SHARD_SCHEMA["version"] == 2
    assert SHARD_SCHEMA["enums"]["lane_type"] == {t.name: int(t) for t in LaneType}
    assert SHARD_SCHEMA["enums"]["lane_mark"] == {m.name: int(m) for m in LaneMark}
    for name, enum in (("lane_type", "lane_type"), ("lane_left_mark", "lane_mark"),
                       ("lane_right_mark", "lane_mark")):  # fmt: skip
        assert SHARD_SCHEMA["arrays"][name] == {**SHARD_SCHEMA["arrays"][name], "enum": enum,
                                                "level": "lane", "dtype": "int8"}  # fmt: skip


def test_lane_enums_are_av2s() -> None:
    seg = av2_module("map.lane_segment")
    assert [t.name for t in LaneType] == [t.value for t in seg.LaneType]
    assert [m.name for m in LaneMark] == [m.value for m in seg.LaneMarkType]


@pytest.fixture(scope="module")
def av2_cache(shared_data: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    src = sample_dir(shared_data)
    base = tmp_path_factory.mktemp("lane_attrs")
    parquet = copy_scenario(src, base / "raw" / "val")
    build_cache(base / "raw", None, base / "cache",
                config=CacheConfig(format="av2", scene=av2_scene_config()))  # fmt: skip
    return base / "cache", parquet


def test_av2_lane_attributes_are_stored_and_read_back(av2_cache: tuple[Path, Path]) -> None:
    cache, parquet = av2_cache
    scene = open_cache(cache, "val").scene(0)
    m = read_map(map_file_for(parquet), "austin")
    row = {int(lane_id): i for i, lane_id in enumerate(m.lanes.lane_id.tolist())}
    rows = np.array([row[int(k)] for k in scene.lane_id])
    assert scene.num_lanes > 0
    lane_type, left, right = scene.lane_labels()
    assert [LaneType(int(t)).name for t in lane_type] == [m.lane_type[i] for i in rows]
    assert [LaneMark(int(k)).name for k in left] == [m.left_mark[i] for i in rows]
    assert [LaneMark(int(k)).name for k in right] == [m.right_mark[i] for i in rows]
    inter = np.where(m.lanes.is_intersection[rows], 1, -1)
    np.testing.assert_array_equal(scene.lane_intersection, inter)
    assert {LaneType(int(t)).name for t in lane_type} == {"VEHICLE", "BIKE"}  # the sample's


def test_a_version_1_cache_is_refused_with_the_fix(av2_cache: tuple[Path, Path]) -> None:
    cache, _ = av2_cache
    version = open_cache(cache, "val").root
    assert isinstance(version, Path)
    path = version / mf.MANIFEST
    manifest = json.loads(path.read_text())
    path.write_text(json.dumps({**manifest, "shard_schema_version": 1}))
    try:
        with pytest.raises(CacheError, match="shard schema version 1; this ftgn reads version 2: "
                           "rebuild the cache"):  # fmt: skip
            open_cache(cache, "val")
    finally:
        path.write_text(json.dumps(manifest))


def test_the_model_reads_lane_attributes_only_when_opted_in(av2_cache: tuple[Path, Path]) -> None:
    import torch

    from ftgn.modeling.collate import Sample, collate
    from ftgn.modeling.model import FTGN, ModelConfig
    from ftgn.pipeline.vectors import LANE_ATTRIBUTE_LAYOUT, VECTOR_COLUMNS, vectorize

    cache, _ = av2_cache
    scene = open_cache(cache, "val").scene(0)
    sample = Sample(scene, vectorize(scene), scene.future_xy)
    off = ModelConfig(obs_steps=50, future_steps=60, hidden=16)
    on = ModelConfig(obs_steps=50, future_steps=60, hidden=16, lane_attributes=True)
    plain, extra = collate([sample], off), collate([sample], on)
    c = len(VECTOR_COLUMNS)
    assert plain.vectors.shape[-1] == c and extra.vectors.shape[-1] == c + 6
    torch.testing.assert_close(extra.vectors[..., :c], plain.vectors, rtol=0, atol=0)
    # Bike-lane vectors are flagged; agent vectors carry no attributes.
    lane_type = scene.lane_labels()[0]
    bike = np.flatnonzero(lane_type == LaneType.BIKE)
    assert bike.size and not extra.vectors[: scene.num_agents, :, c:].any()
    is_bike = c + list(LANE_ATTRIBUTE_LAYOUT).index("is_bike")
    valid = extra.vector_mask[scene.num_agents + bike]
    assert bool((extra.vectors[scene.num_agents + bike, :, is_bike][valid] == 1).all())
    torch.manual_seed(0)
    m_off = FTGN(off).eval()
    torch.manual_seed(0)
    m_on = FTGN(on).eval()
    assert sum(p.numel() for p in m_on.parameters()) == sum(p.numel() for p in m_off.parameters())
    with torch.no_grad():
        a, b = m_off(plain).trajectories, m_on(extra).trajectories
    assert torch.isfinite(b).all() and not torch.equal(a, b)  # the attributes reach the output
