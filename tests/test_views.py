"""Views: selections of versions without copies (where, sample, first, merge, merged versions),
read like any version (loader order, resume, workers), lineage, and a damaged parent named."""

from __future__ import annotations

import dataclasses
import json
import shutil
import subprocess
from collections.abc import Callable
from pathlib import Path

import numpy as np
import polars as pl
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from test_data import _advance, assert_resumes, epoch_ids, ids, loader_ids, stream
from torch.utils.data import DataLoader
from typer.testing import CliRunner

from ftgn.cli.prep import app
from ftgn.errors import CacheError, ConfigError, CorruptShardError
from ftgn.modeling.data import ShardStream, make_loader
from ftgn.pipeline.cache.builder.driver import build_cache
from ftgn.pipeline.cache.index import columns as ix
from ftgn.pipeline.cache.read.shard_sources import restrict_shard
from ftgn.pipeline.cache.read.split_reader import CacheSplit, open_cache, open_manifest
from ftgn.pipeline.cache.store import manifest as mf
from ftgn.pipeline.cache.store.shard_decode import read_shard
from ftgn.pipeline.cache.summary.stats import cache_stats
from ftgn.pipeline.cache.verify.check import check_cache
from ftgn.pipeline.cache.views.make import ViewSpec, make_view, sample_value, view_id
from ftgn.pipeline.config import AugmentConfig, CacheConfig
from ftgn.pipeline.records import SceneRecord

CFG = CacheConfig(scenes_per_shard=6, augment=AugmentConfig(variants=2))


@pytest.fixture(scope="module")
def built(synth_raw: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A cache root (40 synthetic scenes in shards of 6, 2 augmentation variants) that tests
    add views to but never damage."""
    root = tmp_path_factory.mktemp("views") / "cache"
    build_cache(synth_raw, synth_raw / "map_files", root, workers=1, config=CFG)
    return root


@pytest.fixture
def root(built: Path, tmp_path: Path) -> Path:
    """A private copy of the built root, free to damage."""
    return Path(shutil.copytree(built, tmp_path / "cache"))


def base(root: Path) -> Path:
    return Path(mf.resolve_version(root))


def scene_ids(where: Path, split: str) -> list[str]:
    return [s.scene_id for s in open_cache(where, split)]


def index_of(where: Path) -> pl.DataFrame:
    version, manifest = open_manifest(where)
    table = ix.read_index(version, manifest)
    assert table is not None
    return table


def assert_same_scene(a: SceneRecord, b: SceneRecord) -> None:
    for f in dataclasses.fields(a):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if isinstance(x, np.ndarray):
            np.testing.assert_array_equal(x, y, err_msg=f.name)
        else:
            assert x == y, f.name


# -- a view holds no shard and reads the parent's scenes ---------------------------------------
def test_a_view_copies_no_shard_and_reads_the_same_scenes(built: Path) -> None:
    report = make_view([built], "half", ViewSpec(sample_fraction=0.5, sample_seed=1))
    folder = built / "half"
    assert sorted(p.name for p in folder.iterdir()) == ["index.parquet", "manifest.json"]
    assert report.bytes_written == sum(p.stat().st_size for p in folder.iterdir()) < 100_000
    parent = {s: {r.scene_id: i for i, r in enumerate(open_cache(built, s))} for s in report.splits}
    for split, n in report.splits.items():
        view, full = open_cache(folder, split), open_cache(built, split)
        assert len(view) == n <= len(full)
        for i, scene in enumerate(view):
            j = parent[split][scene.scene_id]
            assert_same_scene(scene, full.scene(j))
            for k in range(view.num_variants):
                got, want = view.augmentation(i, k), full.augmentation(j, k)
                assert got.scale == want.scale
                np.testing.assert_array_equal(got.offsets, want.offsets)
    assert 0 < report.splits["train"] < len(open_cache(built, "train"))
    manifest = mf.read_manifest(folder)
    assert (manifest["schema_version"], manifest["kind"], manifest["name"]) == (2, "view", "half")
    assert [p["name"] for p in manifest["parents"]] == [base(built).name]
    assert [p["name"] for p in manifest["sources"]] == [base(built).name]
    assert check_cache(folder).problems == []


@settings(max_examples=25, deadline=None)
@given(data=st.data())
def test_restrict_shard_is_the_selected_scenes(built: Path, data: st.DataObject) -> None:
    """``restrict_shard`` slices every level of the flat layout (scenes, agents, points, lanes,
    edges, nodes, text) right, checked scene by scene against the full decode."""
    version = base(built)
    shard = read_shard(version, "train/shard-00002.zarr")
    rows = sorted(data.draw(st.sets(st.integers(0, len(shard) - 1), min_size=1)))
    sub = restrict_shard(shard, np.asarray(rows, np.int64))
    assert sub.scene_ids == [shard.scene_ids[r] for r in rows]
    for k, r in enumerate(rows):
        assert_same_scene(sub.scene(k, "train"), shard.scene(r, "train"))
        for v in range(2):
            assert sub.augmentation(k, v)[0] == shard.augmentation(r, v)[0]
            np.testing.assert_array_equal(sub.augmentation(k, v)[1], shard.augmentation(r, v)[1])


# -- selections ---------------------------------------------------------------------------------
def test_sample_is_reproducible_nested_and_independent_of_order(built: Path) -> None:
    a = make_view([built], "s30", ViewSpec(sample_fraction=0.3, sample_seed=4))
    b = make_view([built], "s30-again", ViewSpec(sample_fraction=0.3, sample_seed=4))
    small = make_view([built], "s20", ViewSpec(sample_fraction=0.2, sample_seed=4))
    other = make_view([built], "s30-seed5", ViewSpec(sample_fraction=0.3, sample_seed=5))
    assert a.version_id == b.version_id != other.version_id  # the name is not in the id
    for split in a.splits:
        everyone = scene_ids(built, split)
        want = [s for s in everyone if sample_value(4, s) < 0.3]  # only (seed, id) decide
        assert scene_ids(built / "s30", split) == want == scene_ids(built / "s30-again", split)
        assert set(scene_ids(built / "s20", split)) <= set(want)
    assert scene_ids(built / "s30-seed5", "train") != scene_ids(built / "s30", "train")
    assert small.splits["train"] < a.splits["train"]


def test_where_is_polars_sql_over_the_index(built: Path) -> None:
    expr = "city = 'PIT' AND agent_speed_mps > 5 AND NOT agent_stops"
    make_view([built], "pit-fast", ViewSpec(where=expr))
    full = index_of(built)
    for split in ("train", "val"):
        want = (
            ix.scenes_of(full, split)
            .filter(
                (pl.col("city") == "PIT") & (pl.col("agent_speed_mps") > 5) & ~pl.col("agent_stops")
            )["scene_id"]
            .to_list()
        )
        assert scene_ids(built / "pit-fast", split) == want and want
        assert {s.city for s in open_cache(built / "pit-fast", split)} == {"PIT"}
    view_index = index_of(built / "pit-fast")
    assert ix.scenes_of(view_index).drop("split", "shard", "row").equals(
        ix.scenes_of(full).filter(pl.col("scene_id").is_in(view_index["scene_id"].implode()))
        .drop("split", "shard", "row")
    )  # fmt: skip


def test_first_and_split(built: Path) -> None:
    report = make_view([built], "debug", ViewSpec(splits=("train", "val"), first=5))
    assert report.splits == {"train": 5, "val": 4}  # val has 4 scenes
    assert scene_ids(built / "debug", "train") == scene_ids(built, "train")[:5]
    assert scene_ids(built / "debug", "val") == scene_ids(built, "val")


def test_merge_is_the_leaderboard_recipe(built: Path) -> None:
    report = make_view([built], "trainval", ViewSpec(merge=("train", "val"), merge_as="trainval"))
    assert report.splits == {"test": 4, "trainval": 36}
    want = scene_ids(built, "train") + scene_ids(built, "val")
    assert scene_ids(built / "trainval", "trainval") == want
    manifest = mf.read_manifest(built / "trainval")
    assert all(s.get("rows") is None for s in manifest["splits"]["trainval"]["shards"])


def test_merging_versions_built_from_different_raw_folders(
    synth_raw: Path, built: Path, tmp_path: Path
) -> None:
    """Two halves of the raw data, built apart into one root, merge into the whole."""
    halves = [tmp_path / "a", tmp_path / "b"]
    for h in halves:
        shutil.copytree(synth_raw / "map_files", h / "map_files")
    for csv in sorted(synth_raw.glob("*/data/*.csv")):
        h = halves[int(csv.stem) % 2]
        (h / csv.parent.relative_to(synth_raw)).mkdir(parents=True, exist_ok=True)
        shutil.copy(csv, h / csv.relative_to(synth_raw))
    root = tmp_path / "cache"
    a, b = (build_cache(h, h / "map_files", root, workers=1, config=CFG) for h in halves)
    make_view([a.version_root, b.version_root], "both", ViewSpec())
    for split in ("train", "val", "test"):
        assert sorted(scene_ids(root / "both", split)) == sorted(scene_ids(built, split))
        assert scene_ids(root / "both", split) == scene_ids(a.version_root, split) + scene_ids(
            b.version_root, split
        )
    assert check_cache(root / "both").problems == []
    # a sample does not depend on the order of the rows: parents swapped, the same scenes
    sample = ViewSpec(sample_fraction=0.5, sample_seed=9)
    make_view([a.version_root, b.version_root], "ab", sample)
    make_view([b.version_root, a.version_root], "ba", sample)
    for split in ("train", "val", "test"):
        ab, ba = scene_ids(root / "ab", split), scene_ids(root / "ba", split)
        assert ab != ba or len(ab) < 2
        assert sorted(ab) == sorted(ba)
    with pytest.raises(CacheError, match="appear twice"):
        make_view([a.version_root, root / "both"], "twice", ViewSpec())
    other = build_cache(halves[0], halves[0] / "map_files", root, workers=1,
                        config=dataclasses.replace(CFG, scenes_per_shard=7))  # fmt: skip
    with pytest.raises(ConfigError, match="differ in config"):
        make_view([a.version_root, other.version_root], "mixed", ViewSpec())


# -- a view of a view -------------------------------------------------------------------------
def test_a_view_of_a_view(root: Path) -> None:
    make_view([root], "sampled", ViewSpec(sample_fraction=0.6, sample_seed=2))
    make_view([root / "sampled"], "sampled-pit", ViewSpec(where="city = 'PIT'"))
    make_view([root], "direct", ViewSpec(where="city = 'PIT'", sample_fraction=0.6, sample_seed=2))
    for split in ("train", "val", "test"):
        assert scene_ids(root / "sampled-pit", split) == scene_ids(root / "direct", split)
    manifest = mf.read_manifest(root / "sampled-pit")
    assert [p["name"] for p in manifest["parents"]] == ["sampled"]
    assert [s["name"] for s in manifest["sources"]] == [
        base(root).name
    ]  # reads the shards directly
    assert check_cache(root / "sampled-pit").problems == []
    shutil.rmtree(root / "sampled")  # the lineage parent goes; the data stays readable
    assert scene_ids(root / "sampled-pit", "train") == scene_ids(root / "direct", "train")
    report = check_cache(root / "sampled-pit")
    assert report.problems == [] and any("parent 'sampled'" in w for w in report.warnings)


# -- a damaged parent is named ----------------------------------------------------------------
def test_a_deleted_parent_is_named(root: Path) -> None:
    make_view([root], "trainval", ViewSpec(merge=("train", "val"), merge_as="trainval"))
    name = base(root).name
    shutil.rmtree(base(root))
    for call in (
        lambda: open_cache(root / "trainval", "trainval"),
        lambda: cache_stats(root / "trainval"),
    ):
        with pytest.raises(CacheError, match=f"version '{name}', which is missing"):
            call()
    problems = check_cache(root / "trainval").problems  # LATEST names it too
    assert any(f"version '{name}', which is missing" in p for p in problems), problems
    res = CliRunner().invoke(app, ["verify", "--cache", str(root / "trainval")])
    assert res.exit_code == 1 and name in res.output


def test_a_replaced_parent_is_named(root: Path, tmp_path: Path) -> None:
    make_view([root], "all", ViewSpec())
    other = build_cache(Path(__file__).parent / "data" / "av1_tiny",
                        Path(__file__).parent / "data" / "av1_tiny" / "map_files", tmp_path / "o",
                        workers=1, config=CFG)  # fmt: skip
    shutil.rmtree(base(root))
    shutil.copytree(other.version_root, base(root))
    with pytest.raises(CacheError, match="replaced"):
        open_cache(root / "all", "train")


def _flip(chunk_dir: Path) -> None:
    chunk = next(p for p in (chunk_dir / "c").rglob("*") if p.is_file())
    data = bytearray(chunk.read_bytes())
    data[len(data) // 2] ^= 0xFF
    chunk.write_bytes(bytes(data))


def test_a_corrupted_parent_shard_is_named_and_refused(root: Path) -> None:
    make_view([root], "early", ViewSpec(splits=("train",), first=8))  # shards 0 and 1 only
    version = base(root)
    _flip(version / "train" / "shard-00003.zarr" / "agent_xy")  # not read by the view
    assert check_cache(root / "early").problems == []
    _flip(version / "train" / "shard-00001.zarr" / "agent_xy")
    problems = check_cache(root / "early").problems
    assert problems == [f"{version.name}/train/shard-00001.zarr: array 'agent_xy' checksum "
                        "mismatch (content changed or truncated)"]  # fmt: skip
    with pytest.raises(CorruptShardError, match=r"shard-00001\.zarr: array 'agent_xy'"):
        list(ShardStream(open_cache(root / "early", "train"), seed=0))
    res = CliRunner().invoke(app, ["verify", "--cache", str(root / "early")])
    assert res.exit_code == 1 and "shard-00001.zarr" in res.output


# -- the loader's guarantees hold for a view ---------------------------------------------------
@pytest.fixture(scope="module")
def sparse(built: Path) -> CacheSplit:
    """A 60% sample of train: every shard contributes some rows, never all."""
    make_view([built], "loader", ViewSpec(splits=("train",), sample_fraction=0.6, sample_seed=3))
    version, manifest = open_manifest(built / "loader")
    return CacheSplit(version, manifest, "train", max_cached_shards=64)


def test_view_epoch_order_is_deterministic(sparse: CacheSplit) -> None:
    first = epoch_ids(sparse)
    assert first == epoch_ids(sparse) and sorted(first) == sorted(s.scene_id for s in sparse)
    assert epoch_ids(sparse, 3, shuffle=False) == [s.scene_id for s in sparse]


@pytest.mark.parametrize("num_workers", [0, 1, 2])
def test_view_batches_independent_of_num_workers(sparse: CacheSplit, num_workers: int) -> None:
    loader = make_loader(stream(sparse), batch_size=4, num_workers=num_workers)
    assert loader_ids(loader) == epoch_ids(sparse, 0)
    assert loader_ids(loader) == epoch_ids(sparse, 1)


def test_view_plain_dataloader(sparse: CacheSplit) -> None:
    loader = DataLoader(stream(sparse), batch_size=None, num_workers=2, collate_fn=lambda s: s)
    assert [s.scene.scene_id for s in loader] == epoch_ids(sparse)


@pytest.mark.parametrize("n", [0, 1, 7, "all"])
def test_view_resume_yields_exactly_the_rest(sparse: CacheSplit, n: int | str) -> None:
    count = len(sparse) if n == "all" else int(n)
    assert_resumes(lambda: stream(sparse), _advance(count))


@pytest.mark.parametrize("num_workers", [0, 2])
def test_view_resume_after_loader_batches(sparse: CacheSplit, num_workers: int) -> None:
    def consume(s: ShardStream) -> int:
        for k, _ in enumerate(make_loader(s, batch_size=4, num_workers=num_workers), start=1):
            if k == 2:
                break
        return 8

    assert_resumes(lambda: stream(sparse, rank=1, world_size=2), consume)


def test_view_decodes_each_shard_once_per_epoch(sparse: CacheSplit) -> None:
    s = ShardStream(open_cache(sparse.root, "train"), seed=3, buffer_size=4, augment=True)
    samples = list(s)
    assert len(samples) == len(sparse) and s.stats.decodes == sparse.num_shards
    assert sparse.num_shards == open_cache(Path(sparse.root).parent, "train").num_shards
    index = {x.scene_id: i for i, x in enumerate(sparse)}
    assert all(x.variant == index[x.scene.scene_id] % 2 for x in samples)
    assert ids(samples) == epoch_ids(sparse, seed=3, buffer_size=4, augment=True)


# -- id, lineage, reruns, refusals -------------------------------------------------------------
def test_view_id_rerun_and_overwrite(root: Path) -> None:
    spec = ViewSpec(where="num_agents > 10")
    parent_id = mf.read_manifest(base(root))["version_id"]
    made = make_view([root], "busy", spec)
    assert (
        made.version_id
        == view_id([parent_id], spec)
        == mf.read_manifest(root / "busy")["version_id"]
    )
    stamp = (root / "busy" / "manifest.json").stat().st_mtime_ns
    again = make_view([root], "busy", spec)
    assert again.up_to_date and again.bytes_written == 0
    assert (root / "busy" / "manifest.json").stat().st_mtime_ns == stamp
    with pytest.raises(ConfigError, match="--overwrite"):
        make_view([root], "busy", ViewSpec(where="num_agents > 12"))
    dead = subprocess.Popen(["true"])
    dead.wait()
    (root / f".busy.incomplete-{dead.pid}").mkdir()  # what a killed run leaves
    replaced = make_view([root], "busy", ViewSpec(where="num_agents > 12"), overwrite=True)
    assert (
        not replaced.up_to_date
        and mf.read_manifest(root / "busy")["version_id"] == replaced.version_id
    )
    assert sorted(p.name for p in root.iterdir() if p.name.startswith(".")) == []
    assert mf.read_latest(mf.find_version(root).parent()) == base(root).name  # LATEST untouched


@pytest.mark.parametrize(
    ("spec", "match"),
    [
        (lambda: ViewSpec(where="cty = 'PIT'"), "unable to find column"),
        (lambda: ViewSpec(where="num_agents + 1"), "not a condition"),
        (lambda: ViewSpec(where="city = 'nowhere'"), "selection is empty"),
        (lambda: ViewSpec(sample_fraction=0.0), r"\(0, 1\]"),
        (lambda: ViewSpec(first=-1), ">= 0"),
        (lambda: ViewSpec(merge=("train",)), "go together"),
        (lambda: ViewSpec(splits=("nope",)), "no split 'nope'"),
        (lambda: ViewSpec(merge=("train", "val"), merge_as="test"), "is a split already"),
        (lambda: ViewSpec(splits=("train",), merge=("train", "val"), merge_as="tv"), "--merge: no split 'val'"),
    ],
    ids=["unknown-column", "not-boolean", "empty", "sample-0", "first-negative", "merge-alone",
         "unknown-split", "merge-onto-split", "merge-of-a-dropped-split"],
)  # fmt: skip
def test_bad_specs_are_config_errors(built: Path, spec: Callable[[], ViewSpec], match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        make_view([built], "bad", spec())
    assert not (built / "bad").exists()


@pytest.mark.parametrize("name", ["v-mine", ".hidden", "a/b", "LATEST"])
def test_bad_names_are_refused(built: Path, name: str) -> None:
    with pytest.raises(ConfigError):
        make_view([built], name, ViewSpec())


def test_a_version_folder_is_never_replaced(root: Path) -> None:
    (root / "notes").mkdir()
    with pytest.raises(ConfigError, match="not a view"):
        make_view([root], "notes", ViewSpec(), overwrite=True)


def test_a_view_manifest_is_refused_by_its_layout_version(root: Path) -> None:
    make_view([root], "all", ViewSpec())
    manifest = mf.read_manifest(root / "all")
    with pytest.raises(CacheError, match="kind"):
        mf.validate_manifest({**manifest, "kind": "other"}, "m")
    entry = manifest["splits"]["train"]["shards"][0]
    for bad in ({"source": "../x"}, {"path": "../../etc/shard"}, {"rows": [2, 1]}):
        forged = json.loads(json.dumps(manifest))
        forged["splits"]["train"]["shards"][0] = {**entry, **bad, "num_scenes": 2}
        with pytest.raises(CacheError):
            mf.validate_manifest(forged, "m")
