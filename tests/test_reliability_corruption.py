"""Corrupt and untrusted caches: named by ``verify``, refused by the training loader, never run.

``test_verify.py`` covers three kinds of damage to one array; here every array of the shard
schema (and the group metadata) gets a flipped byte and a truncated chunk, and the same damage is
shown to stop the training loader (``ShardStream`` / ``make_loader`` / ``train``) with the message
``verify`` prints, by default. Edited manifests are refused by ``open_cache`` as well as by
``verify``, and nothing in a cache (or a checkpoint) is ever unpickled.
"""

from __future__ import annotations

import json
import pickle
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import Any, cast

import pytest
import torch

from ftgn.errors import CacheError, CheckpointError, CorruptShardError
from ftgn.modeling.data import ShardStream, make_loader
from ftgn.modeling.model import ModelConfig
from ftgn.modeling.train import TrainConfig, load_checkpoint, save_checkpoint, train
from ftgn.pipeline.cache.builder.driver import build_cache
from ftgn.pipeline.cache.read.split_reader import open_cache
from ftgn.pipeline.cache.store import manifest as mf
from ftgn.pipeline.cache.store.backends import LocalStore
from ftgn.pipeline.cache.store.checksum import combined_checksum, shard_checksums
from ftgn.pipeline.cache.store.shard_layout import ARRAYS
from ftgn.pipeline.cache.verify.check import verify_cache
from ftgn.pipeline.config import AugmentConfig, CacheConfig

pytestmark = pytest.mark.slow  # the corruption suite, on a cache of its own: `make test`

CFG = CacheConfig(scenes_per_shard=2, augment=AugmentConfig(variants=2))
SHARD = "train/shard-00000.zarr"
TARGETS = [*ARRAYS, "zarr.json"]
"""Every schema array, plus the group metadata (its attributes: schema and version id)."""


@pytest.fixture(scope="module")
def built(tiny_root: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("corrupt") / "cache"
    build_cache(tiny_root, tiny_root / "map_files", root, workers=1, config=CFG)
    assert verify_cache(root) == []
    return cast(Path, mf.resolve_version(root))  # a local cache: a Path


@pytest.fixture
def version(built: Path, tmp_path: Path) -> Path:
    """A private copy of the built version, free to damage."""
    return Path(shutil.copytree(built, tmp_path / built.name))


def target_file(version: Path, name: str) -> Path:
    """The array's chunk (its metadata when the array is empty), or the group's zarr.json."""
    shard = version / SHARD
    if name == "zarr.json":
        return shard / "zarr.json"
    chunks = [p for p in (shard / name / "c").rglob("*") if p.is_file()]
    return chunks[0] if chunks else shard / name / "zarr.json"


def flip(path: Path) -> None:
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0x01
    path.write_bytes(bytes(data))


def truncate(path: Path) -> None:
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])


def loader_error(version: Path) -> CorruptShardError:
    stream = ShardStream(open_cache(version, "train"), seed=0, shuffle=False)
    with pytest.raises(CorruptShardError) as info:
        for _ in make_loader(stream, batch_size=2):
            pass
    return info.value


def checksum_line(name: str) -> str:
    return f"{SHARD}: array {name!r} checksum mismatch (content changed or truncated)"


@pytest.mark.parametrize("damage", [flip, truncate], ids=["flipped-byte", "truncated"])
@pytest.mark.parametrize("name", TARGETS)
def test_damage_is_named_and_refused_by_the_loader(
    version: Path, name: str, damage: Callable[[Path], None]
) -> None:
    damage(target_file(version, name))
    problems = verify_cache(version)
    assert checksum_line(name) in problems, problems
    assert all(p.startswith(f"{SHARD}: ") for p in problems), problems
    err = loader_error(version)
    assert str(err) == f"{version}: {checksum_line(name)}"
    # Other shards still read: the damage is contained to the shard it is in.
    assert open_cache(version, "test").scene(0).scene_id


def test_loader_workers_refuse_with_the_same_message(version: Path) -> None:
    flip(target_file(version, "lane_xy"))
    stream = ShardStream(open_cache(version, "train"), seed=0, shuffle=False)
    with pytest.raises(CorruptShardError, match="worker process") as info:
        list(make_loader(stream, batch_size=2, num_workers=1))
    assert f"{version}: {checksum_line('lane_xy')}" in str(info.value)


def test_training_refuses_a_corrupt_cache(version: Path, tmp_path: Path) -> None:
    flip(target_file(version, "agent_xy"))
    with pytest.raises(CorruptShardError) as info:
        train(
            cache_root=version, split="train", val_split=None, run_dir=tmp_path / "run",
            model_config=ModelConfig(hidden=16),
            train_config=TrainConfig(epochs=1, batch_size=2, num_workers=0, max_steps=1,
                                     augment=False),
        )  # fmt: skip
    assert str(info.value) == f"{version}: {checksum_line('agent_xy')}"


# --------------------------------------------------------------------------- edited manifests


def edit_manifest(version: Path, edit: Callable[[dict[str, Any]], None]) -> None:
    path = version / mf.MANIFEST
    m = json.loads(path.read_text())
    edit(m)
    path.write_text(json.dumps(m))


def shard_entry(m: dict[str, Any]) -> dict[str, Any]:
    entry: dict[str, Any] = m["splits"]["train"]["shards"][0]
    return entry


@pytest.mark.parametrize(
    ("edit", "expected"),
    [
        (lambda m: shard_entry(m).update(path="../../elsewhere/shard-00000.zarr"), "points outside the cache version"),
        (lambda m: shard_entry(m).update(path="/tmp/shard-00000.zarr"), "points outside the cache version"),
        (lambda m: shard_entry(m).update(path="test/shard-00000.zarr"), "points outside the cache version"),
        (lambda m: m.update(schema_version=99), "manifest schema version 99; this ftgn reads version 1"),
        (lambda m: m.update(shard_schema_version=7), "shard schema version 7; this ftgn reads version"),
        (lambda m: m.update(schema="something-else"), "not an ftgn cache manifest"),
    ],
    ids=["dotdot-path", "absolute-path", "other-split-path", "schema-version", "shard-schema-version", "foreign-schema"],
)  # fmt: skip
def test_edited_manifest_is_refused(
    version: Path, edit: Callable[[dict[str, Any]], None], expected: str
) -> None:
    edit_manifest(version, edit)
    with pytest.raises(CacheError, match=expected):
        open_cache(version, "train")
    problems = verify_cache(version)
    assert len(problems) == 1 and expected in problems[0], problems


@pytest.mark.parametrize(
    "edit",
    [
        lambda m: m.update(splits=[]),
        lambda m: m["splits"]["train"].update(shards=5),
        lambda m: shard_entry(m).update(path=3),
        lambda m: shard_entry(m).pop("arrays"),
    ],
    ids=["splits-not-a-mapping", "shards-not-a-list", "path-not-a-string", "no-arrays"],
)
def test_ill_typed_manifest_is_a_cache_error(
    version: Path, edit: Callable[[dict[str, Any]], None]
) -> None:
    edit_manifest(version, edit)
    with pytest.raises(CacheError):
        open_cache(version, "train")
    assert verify_cache(version)


def test_latest_pointing_outside_the_root_is_refused(version: Path) -> None:
    (version.parent / mf.LATEST).write_text("../elsewhere\n")
    with pytest.raises(
        CacheError, match=r"LATEST names '\.\./elsewhere'; expected a version folder"
    ):
        open_cache(version.parent, "train")


def test_consistent_forgery_of_the_shard_schema_is_refused(version: Path) -> None:
    """An attacker who edits a shard's schema version *and* fixes the checksums in the manifest
    still does not get it decoded as the current schema."""
    meta = version / SHARD / "zarr.json"
    doc = json.loads(meta.read_text())
    doc["attributes"]["schema_version"] = 99
    meta.write_text(json.dumps(doc))
    refresh_checksums(version)
    with pytest.raises(CorruptShardError, match="shard schema version 99; expected"):
        open_cache(version, "train").scene(0)
    assert any("attribute 'schema_version' is 99" in p for p in verify_cache(version))


def refresh_checksums(version: Path) -> None:
    sums = shard_checksums(LocalStore(version), SHARD)
    edit_manifest(
        version, lambda m: shard_entry(m).update(arrays=sums, checksum=combined_checksum(sums))
    )


# --------------------------------------------------------------------------- no code from a cache


def forbid_pickle(monkeypatch: pytest.MonkeyPatch) -> None:
    """Make every use of pickle fail loudly."""

    def refuse(*_: object, **__: object) -> None:
        raise AssertionError("pickle was used")

    class Refuse:
        def __init__(self, *_: object, **__: object) -> None:
            refuse()

    for name in ("load", "loads"):
        monkeypatch.setattr(pickle, name, refuse)
    monkeypatch.setattr(pickle, "Unpickler", Refuse)


def test_reading_a_cache_and_a_checkpoint_uses_no_pickle(
    built: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    ckpt = tmp_path / "ckpt.pt"
    save_checkpoint(ckpt, {"model": {"w": torch.zeros(3)}, "step": 1, "dataset_version": "v"})
    forbid_pickle(monkeypatch)
    for split in ("train", "test"):
        samples = list(ShardStream(open_cache(built, split), seed=0, augment=True))
        assert samples and all(s.vectorized().values.size for s in samples)
    assert verify_cache(built) == []
    assert load_checkpoint(ckpt)["step"] == 1


def test_a_pickle_codec_in_a_shard_is_refused(
    version: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A forged array whose metadata asks for a pickle codec (checksums fixed up to match) is
    refused before anything is unpickled."""
    meta = version / SHARD / "lane_xy" / "zarr.json"
    doc = json.loads(meta.read_text())
    doc["codecs"] = [{"name": "numcodecs.pickle", "configuration": {"protocol": 5}}]
    meta.write_text(json.dumps(doc))
    refresh_checksums(version)
    forbid_pickle(monkeypatch)
    with pytest.raises(CorruptShardError, match=r"cannot decode shard \(.*pickle"):
        open_cache(version, "train").scene(0)
    assert any("array 'lane_xy' cannot be decoded" in p for p in verify_cache(version))


class _Exploit:
    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self) -> tuple[object, tuple[Path]]:
        return (Path.touch, (self.marker,))


def test_a_checkpoint_that_would_run_code_is_refused(tmp_path: Path) -> None:
    marker, ckpt = tmp_path / "pwned", tmp_path / "evil.pt"
    torch.save({"model": _Exploit(marker)}, ckpt)
    with pytest.raises(CheckpointError, match="not an ftgn checkpoint"):
        load_checkpoint(ckpt)
    assert not marker.exists()
