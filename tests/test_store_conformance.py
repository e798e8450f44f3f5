"""Store conformance: one suite, run against every :class:`Store` (a local folder, fsspec memory://).

Every tree is made on local disk first (damage included) and then put into the store under test,
so the two implementations answer the very same questions about the very same bytes: the
primitives (listing, reading, sizes, zarr groups), and what is built on them once, for both:
version resolution, manifest reading, shard existence and checksums, decoding, verify and stats.
"""

from __future__ import annotations

import itertools
import json
import shutil
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

import fsspec
import numpy as np
import pytest

from ftgn.errors import CacheError
from ftgn.pipeline.cache.builder.driver import build_cache
from ftgn.pipeline.cache.read.split_reader import open_cache
from ftgn.pipeline.cache.store import manifest as mf
from ftgn.pipeline.cache.store.backends import FsspecStore, LocalStore, Store, as_store
from ftgn.pipeline.cache.store.checksum import check_shard, shard_checksums, shard_files
from ftgn.pipeline.cache.store.shard_decode import decode_arrays, decode_files, read_shard
from ftgn.pipeline.cache.store.shard_layout import ARRAYS
from ftgn.pipeline.cache.summary.stats import cache_stats
from ftgn.pipeline.cache.verify.check import check_cache, verify_cache
from ftgn.pipeline.config import AugmentConfig, CacheConfig

if TYPE_CHECKING:
    import zarr

TREE = {
    "a.txt": b"alpha",
    "sub/b.bin": b"\x00\x01\x02",
    "sub/deeper/c.json": b"{}",
    "sub-dash/x": b"x" * 10,
}
"""Plain files for the primitives ('sub-dash' sorts between 'sub' and 'sub/...' by string)."""
SHARD = "train/shard-00000.zarr"
_bucket = itertools.count()

MakeStore = Callable[[Path], Store]


@pytest.fixture(scope="module")
def built(tiny_root: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A cache root with one version of the tiny fixtures (shards of 2 scenes)."""
    root = tmp_path_factory.mktemp("conformance") / "cache"
    cfg = CacheConfig(scenes_per_shard=2, augment=AugmentConfig(variants=1))
    build_cache(tiny_root, tiny_root / "map_files", root, workers=1, config=cfg)
    return root


@pytest.fixture(params=["local", "memory"])
def make_store(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[MakeStore]:
    """Copy a local folder into the kind of store under test; its store."""
    copies = itertools.count()
    if request.param == "local":

        def local(src: Path) -> Store:
            return LocalStore(Path(shutil.copytree(src, tmp_path / f"store-{next(copies)}")))

        yield local
        return
    fs = fsspec.filesystem("memory")
    base = f"/conformance-{next(_bucket)}"

    def memory(src: Path) -> Store:
        dst = f"{base}/store-{next(copies)}"
        fs.put(str(src), dst, recursive=True)
        return FsspecStore(f"memory://{dst}")

    yield memory
    if fs.exists(base):
        fs.rm(base, recursive=True)


@pytest.fixture
def tree(tmp_path: Path) -> Path:
    src = tmp_path / "tree"
    for rel, data in TREE.items():
        (src / rel).parent.mkdir(parents=True, exist_ok=True)
        (src / rel).write_bytes(data)
    return src


@pytest.fixture
def copy(built: Path, tmp_path: Path) -> Path:
    """A private local copy of the built root, free to damage before it is put in a store."""
    return Path(shutil.copytree(built, tmp_path / "root"))


def version_name(root: Path) -> str:
    return (root / mf.LATEST).read_text().strip()


def chunk_of(array_dir: Path) -> Path:
    (chunk,) = (p for p in (array_dir / "c").rglob("*") if p.is_file())
    return chunk


# --------------------------------------------------------------------------- primitives


def test_files_and_folders(make_store: MakeStore, tree: Path) -> None:
    store = make_store(tree)
    assert store.is_dir() and store.is_dir("sub") and store.is_dir("sub/deeper")
    assert store.is_file("a.txt") and store.is_file("sub/deeper/c.json")
    assert not store.is_file("sub") and not store.is_dir("a.txt")
    assert not store.is_file("nope") and not store.is_dir("nope")
    assert all(store.read_bytes(rel) == data for rel, data in TREE.items())
    with pytest.raises(FileNotFoundError):
        store.read_bytes("nope.txt")


def test_listings(make_store: MakeStore, tree: Path) -> None:
    store = make_store(tree)
    assert [(e.name, e.is_dir) for e in store.entries()] == [
        ("a.txt", False), ("sub", True), ("sub-dash", True),
    ]  # fmt: skip
    assert [(e.name, e.is_dir) for e in store.entries("sub")] == [
        ("b.bin", False),
        ("deeper", True),
    ]
    assert store.entries("nope") == []
    assert store.files() == {rel: len(data) for rel, data in TREE.items()}
    assert store.files("sub") == {"b.bin": 3, "deeper/c.json": 2}
    assert store.files("nope") == {}
    assert store.read_many("sub", ["b.bin", "deeper/c.json"]) == {
        "b.bin": TREE["sub/b.bin"], "deeper/c.json": TREE["sub/deeper/c.json"],
    }  # fmt: skip
    assert store.read_many("sub", []) == {}


def test_child_parent_and_names(make_store: MakeStore, tree: Path) -> None:
    store = make_store(tree)
    sub = store.child("sub")
    assert sub.name == "sub" and sub.read_bytes("b.bin") == TREE["sub/b.bin"]
    assert sub.child("deeper").read_bytes("c.json") == b"{}"
    assert sub.parent() == store and sub != store
    assert store.where("a.txt") == f"{store.where()}/a.txt"
    assert as_store(store.location) == store  # a store's location opens the same store
    assert isinstance(store.location, Path if isinstance(store, LocalStore) else str)


def test_zarr_group_opens_read_only(make_store: MakeStore, built: Path) -> None:
    version = make_store(built).child(version_name(built))
    group = version.open_group(SHARD)
    assert (
        group.attrs["schema"] == "ftgn-shard"
        and cast("zarr.Array[Any]", group["lane_xy"]).shape[1] == 2  # an array, not a subgroup
    )
    with pytest.raises(Exception):  # noqa: B017 - zarr's own read-only error
        group.create_array("x", shape=(1,), dtype="int8")


# --------------------------------------------------------------------------- versions, manifest


def test_version_resolution(make_store: MakeStore, built: Path) -> None:
    root = make_store(built)
    name = version_name(built)
    version = mf.find_version(root)
    assert version == root.child(name) and mf.find_version(version) == version
    assert mf.read_latest(root) == name and mf.read_latest(version) is None
    assert [v.name for v in mf.list_versions(root)] == [name]
    assert mf.resolve_version(root.location) == version.location
    assert mf.read_manifest(version) == json.loads((built / name / mf.MANIFEST).read_text())


def test_only_version_without_latest_and_none(make_store: MakeStore, copy: Path) -> None:
    name = version_name(copy)
    (copy / mf.LATEST).unlink()
    root = make_store(copy)
    assert mf.find_version(root) == root.child(name)
    with pytest.raises(CacheError, match="no cache version here"):
        mf.find_version(root.child(f"{name}/train"))
    assert mf.list_versions(root.child("nope")) == []


def test_latest_outside_the_root_is_refused(make_store: MakeStore, copy: Path) -> None:
    (copy / mf.LATEST).write_text("../elsewhere\n")
    with pytest.raises(CacheError, match=r"LATEST names '\.\./elsewhere'"):
        mf.find_version(make_store(copy))


@pytest.mark.parametrize(
    ("damage", "match"),
    [
        (lambda p: p.unlink(), "no manifest.json; not a complete cache version"),
        (lambda p: p.write_text("{not json"), "unreadable manifest"),
        (lambda p: p.write_text('{"schema": "other"}'), "not an ftgn cache manifest"),
    ],
    ids=["missing", "not-json", "foreign"],
)
def test_bad_manifest_is_a_cache_error(
    make_store: MakeStore, copy: Path, damage: Callable[[Path], None], match: str
) -> None:
    name = version_name(copy)
    damage(copy / name / mf.MANIFEST)
    with pytest.raises(CacheError, match=match):
        mf.read_manifest(make_store(copy).child(name))


# --------------------------------------------------------------------------- shards


def test_checksums_match_the_manifest(make_store: MakeStore, built: Path) -> None:
    version = mf.find_version(make_store(built))
    manifest = mf.read_manifest(version)
    for split in manifest["splits"]:
        for entry in mf.shard_entries(manifest, split):
            assert shard_checksums(version, entry.path) == entry.arrays, entry.path
            assert check_shard(version, entry.path, entry.arrays) == []


def test_damaged_and_missing_shards_are_named(make_store: MakeStore, copy: Path) -> None:
    name = version_name(copy)
    chunk = chunk_of(copy / name / SHARD / "lane_xy")
    chunk.write_bytes(chunk.read_bytes()[:-1])
    shutil.rmtree(copy / name / "test" / "shard-00000.zarr")
    version = make_store(copy).child(name)
    manifest = mf.read_manifest(version)
    (train, *_), (test,) = (mf.shard_entries(manifest, s) for s in ("train", "test"))
    assert check_shard(version, train.path, train.arrays) == [
        f"{SHARD}: array 'lane_xy' checksum mismatch (content changed or truncated)"
    ]
    assert check_shard(version, test.path, test.arrays) == [f"{test.path}: shard folder missing"]


def test_decoding(make_store: MakeStore, built: Path) -> None:
    local = LocalStore(built / version_name(built))
    version = make_store(built).child(version_name(built))
    decoded = decode_arrays(version, SHARD)
    assert decoded.problems == () and set(decoded.columns) == set(ARRAYS)
    want = read_shard(local, SHARD)
    assert all(np.array_equal(decoded.columns[k], want.columns[k]) for k in ARRAYS)
    assert decoded.attrs == want.attrs
    assert read_shard(version, SHARD).scene(1, "train").equals(want.scene(1, "train"))
    some = decode_arrays(version, SHARD, ("city", "lane_xy"))
    assert set(some.columns) == {"city", "lane_xy"} and some.problems == ()


def test_direct_decoding_equals_zarr(make_store: MakeStore, built: Path) -> None:
    """The reader's blosc-direct decoding of the checksummed bytes gives zarr's arrays (values,
    dtypes, shapes, attributes) for every shard, and declines a layout it does not know."""
    version = make_store(built).child(version_name(built))
    manifest = mf.read_manifest(version)
    for split in manifest["splits"]:
        for entry in mf.shard_entries(manifest, split):
            files = shard_files(version, entry.path)
            got = decode_files(files)
            want = decode_arrays(version, entry.path)
            assert got is not None and want.problems == ()
            columns, attrs = got
            assert attrs == want.attrs and set(columns) == set(ARRAYS)
            for k in ARRAYS:
                a, b = columns[k], want.columns[k]
                assert a.dtype == b.dtype and a.shape == b.shape and np.array_equal(a, b), k
                assert a.flags.writeable
    files = dict(shard_files(version, SHARD))
    meta = json.loads(files["lane_xy/zarr.json"])
    meta["codecs"][1]["name"] = "gzip"  # any other codec: zarr's path, which names problems
    assert decode_files({**files, "lane_xy/zarr.json": json.dumps(meta).encode()}) is None
    assert decode_files({k: v for k, v in files.items() if k != "edge_dst/c/0"}) is None
    assert decode_files({**files, "edge_dst/c/0": files["edge_dst/c/0"][:-3]}) is None
    # A whole, valid chunk of another size (another array's) is refused, not decoded into
    # part of the buffer (blosc fills a larger buffer in part without an error).
    columns = decode_arrays(version, SHARD).columns
    assert len(columns["agent_kind"]) != len(columns["lane_turn"])
    assert decode_files({**files, "lane_turn/c/0": files["agent_kind/c/0"]}) is None


def test_a_missing_chunk_is_not_read_as_zeros(make_store: MakeStore, copy: Path) -> None:
    name = version_name(copy)
    chunk = chunk_of(copy / name / SHARD / "edge_dst")
    chunk.unlink()
    decoded = decode_arrays(make_store(copy).child(name), SHARD)
    assert decoded.problems == ("array 'edge_dst' chunk file missing (would read as zeros)",)
    assert "edge_dst" not in decoded.columns


# --------------------------------------------------------------------------- verify, stats, read


def test_verify_stats_and_reading_agree(make_store: MakeStore, built: Path) -> None:
    store = make_store(built)
    report = check_cache(store)
    assert report.problems == [] and report.warnings == [] and report.scenes == 3
    assert report.version == mf.find_version(store)
    got, want = cache_stats(store), cache_stats(built)
    assert got["path"] == report.version.where() and got.pop("path") != want.pop("path")
    assert got == want
    local, other = open_cache(built, "train"), open_cache(store, "train")
    assert all(other.scene(i).equals(local.scene(i)) for i in range(len(local)))


def test_verify_names_damage_alike(make_store: MakeStore, copy: Path) -> None:
    name = version_name(copy)
    chunk = chunk_of(copy / name / SHARD / "agent_xy")
    data = bytearray(chunk.read_bytes())
    data[len(data) // 2] ^= 0xFF
    chunk.write_bytes(bytes(data))
    (copy / name / "train" / ".shard-00009.zarr.incomplete-1").mkdir()
    (copy / name / "train" / ".shard-00009.zarr.incomplete-1" / "zarr.json").write_text("{}")
    report = check_cache(make_store(copy))
    assert report.problems[0] == (
        f"{SHARD}: array 'agent_xy' checksum mismatch (content changed or truncated)"
    )
    assert all(p.startswith(f"{SHARD}: ") for p in report.problems)
    assert report.warnings == [
        "train/.shard-00009.zarr.incomplete-1: leftover of an interrupted build (safe to delete)"
    ]
    assert verify_cache(make_store(copy)) == report.problems
