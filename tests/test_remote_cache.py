"""Cache roots as URLs: ``file://`` everywhere, and read-only fsspec URLs (``memory://`` here)."""

from __future__ import annotations

import itertools
from collections.abc import Iterator
from pathlib import Path
from typing import Any, cast

import fsspec
import pytest
from typer.testing import CliRunner

from ftgn.cli.prep import app
from ftgn.errors import CacheError, ConfigError, CorruptShardError
from ftgn.modeling.data import ShardStream
from ftgn.pipeline.cache.builder.driver import build_cache
from ftgn.pipeline.cache.read.split_reader import open_cache
from ftgn.pipeline.cache.store import backends as storage
from ftgn.pipeline.cache.store import manifest as mf
from ftgn.pipeline.cache.store.backends import FsspecStore, LocalStore
from ftgn.pipeline.cache.store.checksum import shard_checksums
from ftgn.pipeline.config import AugmentConfig, CacheConfig

CFG = CacheConfig(scenes_per_shard=8, augment=AugmentConfig(variants=2))
_bucket = itertools.count()
# The in-memory filesystem (fsspec is untyped), the cache root's path on it, the local version.
Uploaded = tuple[Any, str, Path]


@pytest.fixture(scope="module")
def built(synth_raw: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("url_cache")
    build_cache(synth_raw, synth_raw / "map_files", root, splits=["train", "val"], config=CFG)
    return root


@pytest.fixture
def uploaded(built: Path) -> Iterator[Uploaded]:
    """The built cache root copied into fsspec's in-memory filesystem (as to a bucket)."""
    fs = fsspec.filesystem("memory")
    base = f"/bucket-{next(_bucket)}/cache"
    version = cast(Path, mf.resolve_version(built))  # a local cache: a Path
    fs.put(str(version), f"{base}/{version.name}", recursive=True)
    fs.pipe(f"{base}/{mf.LATEST}", (built / mf.LATEST).read_bytes())
    yield fs, base, version
    fs.rm(base.rsplit("/", 1)[0], recursive=True)


@pytest.mark.parametrize(
    ("location", "expected"),
    [
        ("/data/cache", Path("/data/cache")),
        ("relative/cache", Path("relative/cache")),
        ("file:///data/cache", Path("/data/cache")),
        ("file://localhost/data/my%20cache", Path("/data/my cache")),
        (Path("/data/cache"), Path("/data/cache")),
    ],
    ids=["absolute", "relative", "file-url", "file-url-localhost-quoted", "path"],
)
def test_local_path_of_paths_and_file_urls(location: str | Path, expected: Path) -> None:
    assert storage.local_path(location) == expected
    assert not storage.is_remote(location)


@pytest.mark.parametrize(
    ("location", "match"),
    [
        ("s3://bucket/cache", "no atomic rename"),
        ("gs://bucket/cache", "no atomic rename"),
        ("file://fileserver/share/cache", "mount the share"),
    ],
    ids=["s3", "gs", "file-url-with-host"],
)
def test_building_at_an_object_store_url_is_refused(location: str, match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        storage.local_path(location)


def test_file_url_reads_like_the_path(built: Path) -> None:
    local, url = open_cache(built, "train"), open_cache(f"file://{built}", "train")
    assert isinstance(url.root, Path) and url.root == local.root
    assert all(url.scene(i).equals(local.scene(i)) for i in range(len(local)))


@pytest.mark.slow  # builds a cache through the CLI
def test_cli_builds_at_a_file_url_and_refuses_s3(
    synth_raw: Path, built: Path, tmp_path: Path
) -> None:
    runner = CliRunner()
    args = ["build-cache", str(synth_raw), "--maps", str(synth_raw / "map_files"),
            "--split", "train", "--split", "val", "--scenes-per-shard", "8",
            "--augment-variants", "2", "--workers", "0"]  # fmt: skip
    res = runner.invoke(app, [*args, "--cache", f"file://{tmp_path}/c"])
    assert res.exit_code == 0, res.output
    assert (tmp_path / "c" / mf.LATEST).read_text() == (built / mf.LATEST).read_text()
    res = runner.invoke(app, [*args, "--cache", "s3://bucket/cache"])
    assert res.exit_code == 2 and "no atomic rename" in res.output


def test_remote_checksums_equal_local_ones(uploaded: Uploaded) -> None:
    _, base, version = uploaded
    manifest = mf.read_manifest(version)
    shards = [s["path"] for info in manifest["splits"].values() for s in info["shards"]]
    remote, local = FsspecStore(f"memory://{base}/{version.name}"), LocalStore(version)
    for rel in shards:
        assert shard_checksums(remote, rel) == shard_checksums(local, rel), rel


@pytest.mark.parametrize("split", ["train", "val"])
def test_memory_url_reads_the_same_scenes(uploaded: Uploaded, built: Path, split: str) -> None:
    _, base, _ = uploaded
    local, remote = open_cache(built, split), open_cache(f"memory://{base}", split)
    assert isinstance(remote.root, str) and remote.version_id == local.version_id
    assert len(remote) == len(local)
    assert all(remote.scene(i).equals(local.scene(i)) for i in range(len(local)))
    assert remote.augmentation(0, 1).scale == local.augmentation(0, 1).scale


def test_stream_over_a_memory_url_matches_local(uploaded: Uploaded, built: Path) -> None:
    _, base, _ = uploaded
    streams = [
        ShardStream(open_cache(where, "train"), seed=3, rank=1, world_size=2, augment=True)
        for where in (built, f"memory://{base}")
    ]
    a, b = (list(s) for s in streams)
    assert [x.scene.scene_id for x in a] == [x.scene.scene_id for x in b]
    assert all(
        (x.vectorized().values == y.vectorized().values).all() for x, y in zip(a, b, strict=True)
    )


def test_remote_corruption_and_missing_versions_are_refused(uploaded: Uploaded) -> None:
    fs, base, version = uploaded
    cache = open_cache(f"memory://{base}", "train")
    (chunk,) = fs.find(f"{base}/{version.name}/{cache.shards[0].path}/agent_xy/c")
    blob = bytearray(fs.cat_file(chunk))
    blob[len(blob) // 2] ^= 0xFF
    fs.pipe(chunk, bytes(blob))
    with pytest.raises(CorruptShardError, match="'agent_xy' checksum mismatch"):
        cache.read_shard(0)
    fs.rm(f"{base}/{version.name}/{cache.shards[1].path}", recursive=True)
    with pytest.raises(CorruptShardError, match="shard folder missing"):
        cache.read_shard(1)
    with pytest.raises(CacheError, match="no cache version"):
        open_cache(f"memory://{base}/nothing-here", "train")
    fs.rm(f"{base}/{version.name}/{mf.MANIFEST}")
    with pytest.raises(CacheError, match="no manifest"):
        open_cache(f"memory://{base}", "train")


@pytest.mark.slow  # trains, then evaluates and predicts through the CLI
def test_ftgn_eval_and_predict_read_a_url(uploaded: Uploaded, built: Path, tmp_path: Path) -> None:
    """``ftgn eval`` / ``predict`` on a memory:// root give what they give on the local root."""
    import json

    import h5py

    from ftgn.cli.ftgn import app as ftgn_app
    from ftgn.modeling.model import ModelConfig
    from ftgn.modeling.train import TrainConfig, train

    _, base, _ = uploaded
    run = tmp_path / "run"
    train(cache_root=built, split="train", val_split=None, run_dir=run,
          model_config=ModelConfig(hidden=16),
          train_config=TrainConfig(max_steps=2, batch_size=8, num_workers=0, threads=1))  # fmt: skip
    runner = CliRunner()
    scores = []
    for where in (str(built), f"memory://{base}"):
        res = runner.invoke(ftgn_app, ["eval", "--checkpoint", str(run / "last.pt"),
                                       "--cache", where, "--json"])  # fmt: skip
        assert res.exit_code == 0, res.output
        scores.append(json.loads(res.output))
        out = tmp_path / f"{len(scores)}.h5"
        res = runner.invoke(ftgn_app, ["predict", "--checkpoint", str(run / "last.pt"),
                                       "--cache", where, "--split", "val", "--out", str(out)])  # fmt: skip
        assert res.exit_code == 0, res.output
    assert scores[0] == scores[1] and "FTGN" in scores[0]
    with h5py.File(tmp_path / "1.h5") as a, h5py.File(tmp_path / "2.h5") as b:
        assert sorted(a) == sorted(b) and len(a) > 0
        assert all((a[k][()] == b[k][()]).all() for k in a)


def test_prep_commands_read_a_url(uploaded: Uploaded, built: Path, tmp_path: Path) -> None:
    """``ftgn-prep verify``, ``stats``, ``render`` and ``versions`` on a memory:// root say what they
    say on the local root."""
    import json

    _, base, version = uploaded
    url, runner = f"memory://{base}", CliRunner()
    res = runner.invoke(app, ["verify", "--cache", url])
    assert res.exit_code == 0 and f"ok {version.name}" in res.output, res.output
    local, remote = (json.loads(runner.invoke(app, ["stats","--cache", where, "--json"]).stdout)
                     for where in (str(built), url))  # fmt: skip
    assert remote.pop("path") == f"{url}/{version.name}" and local.pop("path") == str(version)
    assert remote == local
    png = tmp_path / "scene.png"
    res = runner.invoke(
        app,
        ["render", "--cache", url, "--scene", "0", "--split", "val", "--out", str(png)],
    )
    assert res.exit_code == 0 and png.stat().st_size > 10_000, res.output
    res = runner.invoke(app, ["versions", "--cache", url])
    assert res.exit_code == 0 and f"cache versions in {url}" in res.output, res.output
    # the whole version id, marked LATEST
    assert f"* {version.name} (" in res.output and "train 32" in res.output
    fs, _, _ = uploaded
    (chunk,) = fs.find(f"{base}/{version.name}/val/shard-00000.zarr/lane_xy/c")
    fs.pipe(chunk, fs.cat_file(chunk)[:-1])
    res = runner.invoke(app, ["verify", "--cache", url])
    assert (
        res.exit_code == 1
        and "val/shard-00000.zarr: array 'lane_xy' checksum mismatch" in res.output
    )
