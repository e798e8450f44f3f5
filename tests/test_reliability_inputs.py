"""The bad-input corpus (``bad_inputs.py``), end to end: ``build-cache`` and ``inspect`` on one
broken file at a time.

The good files are the tiny fixture plus a twin of ``101.csv`` in PIT (one split keeps each case
to one shard write; splits are built independently anyway). Each case adds one broken file
(``train/data/200.csv``, sorted between good ones, or a broken map) and proves: the build succeeds; exactly the broken input is quarantined, with the exact reason
(file, row or field, and what was expected); every good scene is byte-identical to the clean
build's (each shard array's files hash the same: only the group attributes, which record the
version id, differ); the cache verifies; and ``inspect`` on the file prints the same reason and
exits non-zero.

Decision for "a map with no lanes near the AGENT": the scene is *built* with zero lanes, as
Argoverse's own API would build it; the model handles a lane-less scene (zeros for the lane
attention and pooling), which :func:`test_lane_less_scene_trains` proves.
"""

from __future__ import annotations

import functools
import re
from collections.abc import Callable
from dataclasses import fields
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from bad_inputs import BAD, CASES, Case, shifted, write_good
from typer.testing import CliRunner

from ftgn.cli.prep import app
from ftgn.pipeline.cache.read.split_reader import open_cache
from ftgn.pipeline.cache.store import manifest as mf
from ftgn.pipeline.cache.verify.check import verify_cache
from ftgn.pipeline.records import SceneRecord

runner = CliRunner()


def build(raw: Path, out: Path) -> dict[str, Any]:
    """``ftgn-prep build-cache`` in-process; the manifest of the version it built."""
    r = runner.invoke(
        app, ["build-cache", str(raw), "--maps", str(raw / "map_files"), "--cache", str(out),
              "--workers", "0"],
    )  # fmt: skip
    assert r.exit_code == 0, r.output
    return mf.read_manifest(mf.resolve_version(out))


@pytest.fixture(scope="module")
def clean(tmp_path_factory: pytest.TempPathFactory) -> Callable[[frozenset[str]], Path]:
    """The cache root of a clean build of the good files, less ``exclude`` (built once each)."""

    @functools.cache
    def make(exclude: frozenset[str]) -> Path:
        base = tmp_path_factory.mktemp("clean").resolve()
        write_good(base / "raw", exclude)
        build(base / "raw", base / "cache")
        return base / "cache"

    return make


# --------------------------------------------------------------------------- the checks


def scene_bytes(scene: SceneRecord) -> dict[str, object]:
    """Every field of a record, arrays as (dtype, shape, bytes): equal means byte-identical."""
    out: dict[str, object] = {}
    for f in fields(scene):
        v = getattr(scene, f.name)
        out[f.name] = (v.dtype.str, v.shape, v.tobytes()) if isinstance(v, np.ndarray) else v
    return out


@functools.cache
def scenes(root: Path, split: str) -> dict[str, dict[str, object]]:
    cache = open_cache(root, split)
    return {s.scene_id: scene_bytes(s) for s in cache}


def shard_arrays(root: Path, split: str) -> dict[str, str]:
    """The array checksums of the split's one shard, less the group metadata (version id)."""
    (shard,) = mf.read_manifest(mf.resolve_version(root))["splits"][split]["shards"]
    return {k: v for k, v in shard["arrays"].items() if k != "zarr.json"}


@pytest.mark.slow  # the bad-input matrix: one build per row
@pytest.mark.parametrize("case", CASES, ids=[c.id for c in CASES])
def test_bad_input(case: Case, clean: Callable[[frozenset[str]], Path], tmp_path: Path) -> None:
    base = tmp_path.resolve()
    raw = base / "raw"
    write_good(raw)
    case.damage(raw)
    manifest = build(raw, base / "cache")

    # Exactly the broken input is quarantined, with the exact reason.
    got = {q["file"]: q for q in manifest["quarantine"]}
    assert sorted(got) == sorted(case.quarantined), manifest["quarantine"]
    for rel in case.quarantined:
        q = got[rel]
        assert q["kind"] == case.kind, q
        assert re.fullmatch(re.escape(str(raw / case.blamed)) + case.reason, q["reason"]), q[
            "reason"
        ]
        assert "expected" in q["reason"]

    # Every good scene is built, byte-identical to the clean build's.
    reference = clean(frozenset(case.quarantined))
    want, have = scenes(reference, "train"), scenes(base / "cache", "train")
    assert set(want) <= set(have)
    assert all(have[k] == want[k] for k in want)
    if set(have) == set(want):
        assert shard_arrays(base / "cache", "train") == shard_arrays(reference, "train")
    assert verify_cache(base / "cache") == []

    # inspect prints the quarantine reason and exits non-zero.
    for rel in case.quarantined:
        r = runner.invoke(app, ["inspect", str(raw / rel)])
        assert r.exit_code == 1, r.output
        assert r.output.strip() == f"error: {got[rel]['reason']}"
    if case.kind is None:
        r = runner.invoke(app, ["inspect", str(raw / BAD)])
        assert r.exit_code == 0, r.output
    if (raw / BAD).is_file():
        (raw / BAD).unlink()  # the 200 MB case: free the (sparse) space at once


def test_lane_less_scene_trains(tmp_path: Path) -> None:
    """The no-lanes case builds a zero-lane scene, and the model trains on it (finite loss and
    gradients), so quarantining it is not needed."""
    import torch

    from ftgn.modeling.collate import Sample, collate
    from ftgn.modeling.model import ModelConfig, build_model
    from ftgn.pipeline.vectors import vectorize

    raw = tmp_path.resolve() / "raw"
    write_good(raw)
    (raw / BAD).write_text(shifted(5000.0))
    build(raw, tmp_path / "cache")
    cache = open_cache(tmp_path / "cache", "train")
    lane_less = cache.scene(cache.index_of("200"))
    assert lane_less.num_lanes == 0 and lane_less.num_agents >= 2
    r = runner.invoke(app, ["inspect", str(raw / BAD)])
    assert r.exit_code == 0 and re.search(r"lanes\s+0 \(0 in intersections\)", r.output), r.output
    config = ModelConfig(hidden=16)
    torch.manual_seed(0)
    model = build_model(config)
    batch = collate(
        [
            Sample(scene=s, vectors=vectorize(s), future_xy=s.future_xy)
            for s in (lane_less, cache.scene(0))
        ],
        config,
    )
    loss = model.loss(batch, model(batch))["total"]
    loss.backward()  # type: ignore[no-untyped-call]  # untyped in torch's stubs
    assert torch.isfinite(loss)
    assert all(torch.isfinite(p.grad).all() for p in model.parameters() if p.grad is not None)
