"""The shard cache: round trip, determinism, resume, versioning and quarantine."""

from __future__ import annotations

import contextlib
import dataclasses
import os
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, cast

import numpy as np
import pytest
from helpers import cache_files

from ftgn.errors import CorruptShardError, VersionMismatchError
from ftgn.pipeline.av1.sequence import read_sequence
from ftgn.pipeline.cache.builder.driver import BuildReport, build_cache
from ftgn.pipeline.cache.builder.planning import plan_build
from ftgn.pipeline.cache.read.split_reader import open_cache
from ftgn.pipeline.cache.store import manifest as mf
from ftgn.pipeline.config import AugmentConfig, CacheConfig, SceneConfig
from ftgn.pipeline.format_registry import get_format
from ftgn.pipeline.scene import build_scene

CFG = CacheConfig(scenes_per_shard=6, augment=AugmentConfig(variants=2))


@pytest.fixture(scope="module")
def built(synth_raw: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, BuildReport]:
    root = tmp_path_factory.mktemp("cache")
    report = build_cache(synth_raw, synth_raw / "map_files", root, workers=1, config=CFG)
    return root, report


@pytest.mark.slow  # builds the synthetic cache end to end
def test_round_trip_equals_in_memory_scene_and_city_coordinates(
    built: tuple[Path, BuildReport], synth_raw: Path
) -> None:
    root, report = built
    av1 = get_format("av1")
    maps = av1.open_maps(av1.map_files(synth_raw / "map_files"))
    for split, folder in (("train", "train"), ("val", "val"), ("test", "test_obs")):
        cache = open_cache(root, split)
        assert len(cache) == len(list((synth_raw / folder / "data").glob("*.csv")))
        for i in range(len(cache)):
            s = cache.scene(i)
            path = synth_raw / folder / "data" / f"{s.scene_id}.csv"
            raw = read_sequence(path, split, CFG.scene)
            ref = build_scene(raw, maps[raw.city], split, CFG.scene)
            assert s.equals(ref), s.scene_id
            # Inverse transform of the cached float32 points reproduces the raw city coordinates.
            agent_city = raw.city_xy[: raw.track_offsets[1]]
            assert np.abs(s.to_city(s.agent_points(0)) - agent_city[:20]).max() < 1e-5
            if split != "test":
                assert np.abs(s.to_city(s.future_xy) - agent_city[20:]).max() < 1e-5
            else:
                assert s.future_xy.shape == (0, 2)


@pytest.mark.slow  # builds the synthetic cache end to end
def test_bytes_per_scene_and_manifest(built: tuple[Path, BuildReport]) -> None:
    root, report = built
    _, manifest = mf.resolve_version(root), mf.read_manifest(report.version_root)
    assert manifest["version_id"] == report.version_id
    assert (root / mf.LATEST).read_text().strip() == report.version_root.name
    total = sum(s["num_scenes"] for info in manifest["splits"].values() for s in info["shards"])
    assert total == report.scenes == 40
    assert all(
        s["path"].startswith(split)
        for split, info in manifest["splits"].items()
        for s in info["shards"]
    )


@pytest.mark.slow  # builds the synthetic cache end to end
def test_same_bytes_for_any_worker_count(
    built: tuple[Path, BuildReport], synth_raw: Path, tmp_path: Path
) -> None:
    root, report = built
    other = build_cache(synth_raw, synth_raw / "map_files", tmp_path, workers=2, config=CFG)
    assert other.version_id == report.version_id
    assert cache_files(other.version_root) == cache_files(report.version_root)


@pytest.mark.slow  # builds the synthetic cache end to end
def test_rerun_reuses_everything(built: tuple[Path, BuildReport], synth_raw: Path) -> None:
    root, report = built
    again = build_cache(synth_raw, synth_raw / "map_files", root, workers=1, config=CFG)
    assert again.up_to_date and all(r.reused for r in again.results)


@pytest.mark.slow  # builds the synthetic cache end to end
def test_augmentation_variants_are_deterministic(built: tuple[Path, BuildReport]) -> None:
    root, _ = built
    cache = open_cache(root, "train")
    a, b = cache.augmentation(0, 0), cache.augmentation(0, 1)
    assert CFG.augment.scale_min <= a.scale < CFG.augment.scale_max
    assert a.scale != b.scale
    s = cache.scene(0)
    assert a.offsets.shape == (s.num_nodes, 2)
    short = np.concatenate([np.diff(s.agent_offsets) - 1, np.diff(s.lane_offsets) - 1]) < 3
    assert np.all(a.offsets[short] == 0) and np.any(a.offsets[~short] != 0)


def _augmentations(root: Path) -> dict[str, list[tuple[float, np.ndarray]]]:
    cache = open_cache(root, "train")
    out = {}
    for i in range(len(cache)):
        params = [cache.augmentation(i, k) for k in range(cache.num_variants)]
        out[cache.scene(i).scene_id] = [(p.scale, np.asarray(p.offsets)) for p in params]
    return out


@pytest.mark.slow  # builds the synthetic cache three more times
def test_augmentation_is_the_configs_not_the_code_versions(
    built: tuple[Path, BuildReport],
    synth_raw: Path,
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """Issue #19: the draws derive from the augment config, scene id and variant, so a cache
    rebuilt by other code (another version id), with other shard sizes or more variants, trains
    on the same augmented scenes."""
    root, _ = built
    want = _augmentations(root)
    from ftgn.pipeline.cache.builder.shard_worker import worker_for

    for module in ("planning", "shard_worker"):
        monkeypatch.setattr(
            f"ftgn.pipeline.cache.builder.{module}.code_version", lambda: "0.0+other"
        )
    worker_for.cache_clear()  # this process's worker was made under the real code version
    other = tmp_path / "other"
    cfg = dataclasses.replace(CFG, scenes_per_shard=4, augment=AugmentConfig(variants=3))
    build_cache(synth_raw, synth_raw / "map_files", other, workers=0, config=cfg)
    assert open_cache(other, "train").version_id != open_cache(root, "train").version_id
    got = _augmentations(other)
    monkeypatch.undo()
    worker_for.cache_clear()
    assert sorted(got) == sorted(want)
    for scene_id, variants in want.items():
        for (scale, offsets), (scale2, offsets2) in zip(variants, got[scene_id], strict=False):
            assert scale == scale2, scene_id
            np.testing.assert_array_equal(offsets, offsets2, err_msg=scene_id)
    redrawn = tmp_path / "redrawn"
    cfg = dataclasses.replace(CFG, augment=AugmentConfig(variants=2, scale_max=1.2))
    build_cache(synth_raw, synth_raw / "map_files", redrawn, workers=0, config=cfg)
    first = next(iter(want))
    assert _augmentations(redrawn)[first][0][0] != want[first][0][0]


@pytest.mark.slow  # SIGKILL
def test_resume_after_kill_matches_clean_build(
    built: tuple[Path, BuildReport], synth_raw: Path, tmp_path: Path
) -> None:
    _, report = built
    cmd = [
        sys.executable, "-c", "from ftgn.cli.prep import main; main()", "build-cache",
        str(synth_raw), "--maps", str(synth_raw / "map_files"), "--cache", str(tmp_path),
        "--workers", "2", "--scenes-per-shard", "6", "--augment-variants", "2",
    ]  # fmt: skip
    proc = subprocess.Popen(
        cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True
    )
    vroot = tmp_path / report.version_root.name
    deadline = time.monotonic() + 120
    # Kill the whole process group (main and workers) as soon as one shard is finished and
    # others are in flight.
    while time.monotonic() < deadline and proc.poll() is None:
        if vroot.is_dir() and list(vroot.glob("*/shard-*.zarr")):
            break
        time.sleep(0.002)
    with contextlib.suppress(ProcessLookupError):  # a build that finished has no group left
        os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    if (vroot / mf.MANIFEST).exists():
        pytest.skip("the build finished before it could be interrupted")
    with pytest.raises(Exception):  # noqa: B017 - an interrupted version is not readable
        open_cache(vroot, "train")
    resumed = build_cache(synth_raw, synth_raw / "map_files", tmp_path, workers=2, config=CFG)
    assert any(r.reused for r in resumed.results)
    assert cache_files(resumed.version_root) == cache_files(report.version_root)
    assert not list(resumed.version_root.rglob("*.incomplete-*"))


def _config_variants() -> list[tuple[str, CacheConfig]]:
    base = CacheConfig()
    out = []
    for f in dataclasses.fields(CacheConfig):
        value = getattr(base, f.name)
        if dataclasses.is_dataclass(value):
            # A field's value: an instance (is_dataclass narrows to "instance or class").
            nested = cast(Any, value)
            for g in dataclasses.fields(value):
                old = getattr(value, g.name)
                bump: dict[type, Callable[[Any], Any]] = {
                    bool: (lambda v: not v),
                    int: (lambda v: v + 1),
                    float: (lambda v: v * 1.01 + 0.01),
                    str: (lambda v: "agent" if v != "agent" else "all_agents"),
                    tuple: (lambda v: (*v, "XYZ")),
                }
                new = bump[type(old)](old)
                out.append(
                    (
                        f"{f.name}.{g.name}",
                        dataclasses.replace(
                            base, **{f.name: dataclasses.replace(nested, **{g.name: new})}
                        ),
                    )
                )
        elif f.name != "format":  # another format reads other inputs: test_av2.py covers it
            out.append((f.name, dataclasses.replace(base, **{f.name: value + 1})))
    return out


def test_any_config_field_or_input_byte_changes_version_id(tiny_root: Path, tmp_path: Path) -> None:
    raw = tmp_path / "raw"
    shutil.copytree(tiny_root, raw)
    maps = raw / "map_files"
    base = plan_build(raw, maps, tmp_path / "c", None, CacheConfig()).version_id
    seen = {base}
    for name, cfg in _config_variants():
        vid = plan_build(raw, maps, tmp_path / "c", None, cfg).version_id
        assert vid not in seen, name
        seen.add(vid)
    for target in (
        raw / "train" / "data" / "101.csv",
        maps / "pruned_argoverse_MIA_10316_vector_map.xml",
    ):
        data = bytearray(target.read_bytes())
        data[-3] = (data[-3] + 1) % 256
        target.write_bytes(bytes(data))
        vid = plan_build(raw, maps, tmp_path / "c", None, CacheConfig()).version_id
        assert vid not in seen, target.name
        seen.add(vid)
    assert plan_build(raw, maps, tmp_path / "c", None, CacheConfig()).version_id in seen  # stable


def test_new_version_explained_or_refused(tiny_root: Path, tmp_path: Path) -> None:
    root = tmp_path / "cache"
    first = build_cache(tiny_root, tiny_root / "map_files", root, config=CacheConfig())
    changed = CacheConfig(scene=SceneConfig(edge_distance_m=2.5))
    with pytest.raises(VersionMismatchError, match="edge_distance_m"):
        build_cache(
            tiny_root, tiny_root / "map_files", root, config=changed, refuse_new_version=True
        )
    second = build_cache(tiny_root, tiny_root / "map_files", root, config=changed)
    assert second.version_id != first.version_id
    assert any("edge_distance_m: 2.0 → 2.5" in why for why in second.previous)
    assert [p.name for p in mf.list_versions(root)] == sorted(
        [first.version_root.name, second.version_root.name]
    )
    assert open_cache(root, "train").version_id == second.version_id  # LATEST


def test_quarantine_keeps_good_scenes(shared_data: Path, tiny_root: Path, tmp_path: Path) -> None:
    raw = tmp_path / "raw"
    shutil.copytree(tiny_root, raw)
    clean = build_cache(
        tiny_root, tiny_root / "map_files", tmp_path / "clean", config=CacheConfig()
    )
    shutil.copy(shared_data / "av1" / "too_short_0.csv", raw / "train" / "data" / "too_short_0.csv")
    report = build_cache(raw, raw / "map_files", tmp_path / "dirty", config=CacheConfig())
    assert [q["file"] for q in report.quarantined] == ["train/data/too_short_0.csv"]
    q = report.quarantined[0]
    assert (
        q["kind"] == "SequenceError"
        and "too_short_0.csv" in q["reason"]
        and "expected 50" in q["reason"]
    )
    lines = (report.version_root / mf.QUARANTINE).read_text().splitlines()
    assert len(lines) == 1 and "too_short_0.csv" in lines[0]
    assert mf.read_manifest(report.version_root)["quarantine"] == report.quarantined
    for split in ("train", "test"):
        a, b = open_cache(clean.version_root, split), open_cache(report.version_root, split)
        assert len(a) == len(b)
        assert all(a.scene(i).equals(b.scene(i)) for i in range(len(a)))


@pytest.mark.slow  # builds the synthetic cache end to end
def test_reader_refuses_corrupt_shard(built: tuple[Path, BuildReport], tmp_path: Path) -> None:
    _, report = built
    copy = tmp_path / "v"
    shutil.copytree(report.version_root, copy)
    chunk = copy / "train" / "shard-00000.zarr" / "lane_xy" / "c" / "0" / "0"
    data = bytearray(chunk.read_bytes())
    data[len(data) // 2] ^= 0xFF
    chunk.write_bytes(bytes(data))
    cache = open_cache(copy, "train")
    with pytest.raises(CorruptShardError, match=r"shard-00000.zarr: array 'lane_xy'"):
        cache.scene(0)
    assert cache.scene(len(cache) - 1).scene_id  # other shards still read


def test_shard_of_only_bad_files_is_empty_not_fatal(tiny_root: Path, tmp_path: Path) -> None:
    raw = tmp_path / "raw"
    shutil.copytree(tiny_root, raw)
    (raw / "train" / "data" / "999.csv").write_text("TIMESTAMP,TRACK_ID\n")
    report = build_cache(
        raw, raw / "map_files", tmp_path / "c", config=CacheConfig(scenes_per_shard=1)
    )
    assert [q["file"] for q in report.quarantined] == ["train/data/999.csv"]
    cache = open_cache(report.version_root, "train")
    assert cache.num_shards == 3 and len(cache) == 2
    assert [cache.scene(i).scene_id for i in range(2)] == ["101", "102"]
