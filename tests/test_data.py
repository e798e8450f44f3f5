"""ShardStream / StreamLoader: epoch order, ranks, workers, resume, augmentation, memory."""

from __future__ import annotations

import dataclasses
import textwrap
import time
from collections import Counter
from collections.abc import Callable, Iterable, Iterator
from functools import partial
from pathlib import Path
from typing import Any, TypeVar

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from torch.utils.data import DataLoader, get_worker_info

import ftgn.modeling.data
from ftgn.errors import ConfigError
from ftgn.modeling.batch import Batch
from ftgn.modeling.collate import Sample, collate
from ftgn.modeling.data import UNAUGMENTED, ShardStream, make_loader, plan_epoch
from ftgn.modeling.model.model_config import ModelConfig
from ftgn.pipeline.cache.builder.driver import build_cache
from ftgn.pipeline.cache.read.split_reader import CacheSplit, open_cache, open_manifest
from ftgn.pipeline.config import AugmentConfig, CacheConfig

CFG = CacheConfig(scenes_per_shard=6, augment=AugmentConfig(variants=2))
BUFFER = 5


@pytest.fixture(scope="module")
def root(synth_raw: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("data_cache")
    build_cache(synth_raw, synth_raw / "map_files", out, splits=["train"], workers=1, config=CFG)
    return out


@pytest.fixture(scope="module")
def cache(root: Path) -> CacheSplit:
    """Shared by the module's streams; its LRU keeps every shard (the memory test opens its own)."""
    version, manifest = open_manifest(root)
    return CacheSplit(version, manifest, "train", max_cached_shards=64)


def stream(cache: CacheSplit, **kw: Any) -> ShardStream:
    return ShardStream(cache, **{"seed": 7, "buffer_size": BUFFER, **kw})


def ids(samples: Iterable[Sample]) -> list[str]:
    return [s.scene.scene_id for s in samples]


def loader_ids(loader: Iterable[Iterable[Sample]]) -> list[str]:
    return [s.scene.scene_id for batch in loader for s in batch]


def epoch_ids(cache: CacheSplit, epoch: int = 0, **kw: Any) -> list[str]:
    s = stream(cache, **kw)
    s.set_epoch(epoch)
    return ids(s)


T = TypeVar("T")


def _identity(sample: T) -> T:
    return sample


def test_cache_has_uneven_shards(cache: CacheSplit) -> None:
    sizes = [s.num_scenes for s in cache.shards]
    assert len(sizes) >= 4 and len(set(sizes)) > 1 and cache.num_variants == 2


# -- order --------------------------------------------------------------------------------------
def test_epoch_order_is_deterministic_and_a_permutation(cache: CacheSplit) -> None:
    first = epoch_ids(cache)
    assert first == epoch_ids(cache)
    assert sorted(first) == sorted(s.scene_id for s in cache)
    assert first != epoch_ids(cache, seed=8)


def test_epochs_differ(cache: CacheSplit) -> None:
    e0, e1 = epoch_ids(cache, 0), epoch_ids(cache, 1)
    assert e0 != e1 and sorted(e0) == sorted(e1)


def test_no_shuffle_is_cache_order(cache: CacheSplit) -> None:
    assert epoch_ids(cache, 3, shuffle=False) == [s.scene_id for s in cache]


@pytest.mark.parametrize("num_workers", [0, 1, 2])
def test_batches_independent_of_num_workers(cache: CacheSplit, num_workers: int) -> None:
    """Two epochs through persistent workers equal the in-process order (set_epoch reaches them)."""
    loader = make_loader(stream(cache), batch_size=4, num_workers=num_workers)
    assert len(loader) == -(-len(cache) // 4)
    assert loader_ids(loader) == epoch_ids(cache, 0)
    assert loader.epoch == 1
    assert loader_ids(loader) == epoch_ids(cache, 1)


def test_slow_worker_start_does_not_shift_its_chunks(
    cache: CacheSplit, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Regression: a worker that starts after the main process has consumed batches of the other
    worker must still begin at the iteration's start, not at the live position."""
    original = ShardStream.iter_chunks

    def slow(self: ShardStream, *args: Any, **kw: Any) -> Iterator[Sample]:
        info = get_worker_info()
        if info is not None and info.id == 1:
            time.sleep(0.5)
        return original(self, *args, **kw)

    monkeypatch.setattr(ShardStream, "iter_chunks", slow)  # forked workers inherit the patch
    s = stream(open_cache(cache.root, "train"))  # a fresh LRU: the workers decode and verify
    s.advance(2)
    assert loader_ids(make_loader(s, batch_size=3, num_workers=2)) == epoch_ids(cache)[2:]


def test_plain_dataloader_over_samples_is_worker_independent(cache: CacheSplit) -> None:
    loader = DataLoader(stream(cache), batch_size=None, num_workers=2, collate_fn=_identity)
    assert [s.scene.scene_id for s in loader] == epoch_ids(cache)


# -- ranks --------------------------------------------------------------------------------------
@pytest.mark.parametrize("world", [2, 3])
@pytest.mark.parametrize("drop_last", [False, True])
def test_ranks_are_disjoint_equal_and_cover(cache: CacheSplit, world: int, drop_last: bool) -> None:
    per_rank = [
        epoch_ids(cache, 1, rank=r, world_size=world, drop_last=drop_last) for r in range(world)
    ]
    total = len(cache)
    n = total // world if drop_last else -(-total // world)
    assert {len(p) for p in per_rank} == {n}
    assert all(len(stream(cache, rank=r, world_size=world, drop_last=drop_last)) == n
               for r in range(world))  # fmt: skip
    counts = Counter(i for p in per_rank for i in p)
    assert len(counts) == min(total, n * world)
    if drop_last:
        assert set(counts.values()) == {1}
        return
    # Padding repeats the first n * world - total scenes of the epoch order, once each.
    repeats = sorted(i for i, c in counts.items() if c == 2)
    assert max(counts.values()) <= 2 and len(repeats) == n * world - total
    shards = stream(cache, world_size=1).plan(1)
    epoch_order = [cache.scene(int(i)).scene_id for i in shards.scene_index[: len(repeats)]]
    assert sorted(epoch_order) == repeats


@settings(max_examples=60, deadline=None)
@given(
    counts=st.lists(st.integers(0, 9), min_size=1, max_size=8),
    world=st.integers(1, 5),
    drop_last=st.booleans(),
    buffer=st.integers(1, 12),
    epoch=st.integers(0, 3),
)
def test_plans_partition_the_epoch(
    counts: list[int], world: int, drop_last: bool, buffer: int, epoch: int
) -> None:
    """Index-level: rank blocks concatenate to the (padded) epoch order; orders are permutations."""
    plans = [
        plan_epoch(
            counts,
            seed=1,
            epoch=epoch,
            rank=r,
            world_size=world,
            shuffle=True,
            buffer_size=buffer,
            drop_last=drop_last,
        )
        for r in range(world)
    ]
    total = sum(counts)
    n = total // world if drop_last else -(-total // world)
    assert all(len(p) == n for p in plans)
    assert all(np.array_equal(np.sort(p.order), np.arange(n)) for p in plans)
    blocks = np.concatenate([p.scene_index for p in plans])
    full = plan_epoch(counts, seed=1, epoch=epoch, rank=0, world_size=1, shuffle=True,
                      buffer_size=buffer, drop_last=False).scene_index  # fmt: skip
    assert sorted(full.tolist()) == list(range(total))
    if total:
        assert np.array_equal(blocks, np.resize(full, n * world))
    starts = np.cumsum([0, *counts])
    for p in plans:
        assert np.array_equal(starts[p.source_shard] + p.source_local, p.scene_index)


# -- resume -------------------------------------------------------------------------------------
def assert_resumes(make: Callable[[], ShardStream], consume: Callable[[ShardStream], int]) -> None:
    """Consume part of an epoch, save, restore into a new stream: the rest equals the tail."""
    reference = make()
    epoch = reference.epoch
    full, following = ids(reference), None
    reference.set_epoch(epoch + 1)
    following = ids(reference)
    first = make()
    n = consume(first)
    state = first.state_dict()
    assert (state["epoch"], state["consumed"]) == (epoch, n)
    second = make()
    second.load_state_dict(state)
    loader = make_loader(second, batch_size=3)
    assert loader_ids(loader) == full[n:]
    assert loader.state_dict()["epoch"] == epoch + 1
    assert loader_ids(loader) == following


def _advance(n: int) -> Callable[[ShardStream], int]:
    def consume(s: ShardStream) -> int:
        s.advance(n)
        return n

    return consume


@pytest.mark.parametrize("n", [0, 1, 7, "all"])
def test_resume_after_advance(cache: CacheSplit, n: int | str) -> None:
    n = len(cache) if n == "all" else n
    assert_resumes(lambda: stream(cache), _advance(int(n)))


@settings(max_examples=8, deadline=None)
@given(n=st.integers(0, 40), epoch=st.integers(0, 2), rank=st.integers(0, 2))
def test_resume_anywhere(cache: CacheSplit, n: int, epoch: int, rank: int) -> None:
    def make() -> ShardStream:
        s = stream(cache, rank=rank, world_size=3)
        s.set_epoch(epoch)
        return s

    assert_resumes(make, _advance(min(n, len(make()))))


@pytest.mark.parametrize("num_workers", [0, 2])
def test_resume_after_loader_batches(cache: CacheSplit, num_workers: int) -> None:
    def consume(s: ShardStream) -> int:
        loader = make_loader(s, batch_size=4, num_workers=num_workers)
        for k, _ in enumerate(loader, start=1):
            if k == 3:
                break
        return 12

    assert_resumes(lambda: stream(cache), consume)


def test_break_and_continue_with_persistent_workers(cache: CacheSplit) -> None:
    loader = make_loader(stream(cache), batch_size=4, num_workers=2)
    head = []
    for batch in loader:
        head += ids(batch)
        if len(head) == 8:
            break
    assert head + loader_ids(loader) == epoch_ids(cache)
    assert (loader.epoch, loader.stream.consumed) == (1, 0)


def test_refuses_other_world_size_and_order(cache: CacheSplit) -> None:
    state = stream(cache, rank=1, world_size=2).state_dict()
    with pytest.raises(ConfigError, match="world size"):
        stream(cache, rank=1, world_size=3).load_state_dict(state)
    with pytest.raises(ConfigError, match="seed"):
        stream(cache, rank=1, world_size=2, seed=8).load_state_dict(state)
    with pytest.raises(ConfigError, match="advance"):
        stream(cache).advance(len(cache) + 1)


def test_set_epoch_keeps_a_resumed_position(cache: CacheSplit) -> None:
    s = stream(cache)
    s.load_state_dict({**s.state_dict(), "epoch": 2, "consumed": 5})
    s.set_epoch(2)
    assert (s.epoch, s.consumed) == (2, 5)
    s.set_epoch(3)
    assert (s.epoch, s.consumed) == (3, 0)


# -- samples ------------------------------------------------------------------------------------
def test_augmentation_is_deterministic_and_applied(cache: CacheSplit) -> None:
    plain = {s.scene.scene_id: s for s in stream(cache)}
    runs = [list(stream(cache, augment=True)) for _ in range(2)]
    index = {cache.scene(i).scene_id: i for i in range(len(cache))}
    for a, b in zip(*runs, strict=True):
        assert a.variant == b.variant == index[a.scene.scene_id] % 2
        np.testing.assert_array_equal(a.vectorized().values, b.vectorized().values)
        np.testing.assert_array_equal(a.future_xy, b.future_xy)
        base = plain[a.scene.scene_id]
        assert base.variant == UNAUGMENTED
        scale = cache.augmentation(index[a.scene.scene_id], a.variant).scale
        np.testing.assert_allclose(a.future_xy, base.future_xy * scale, rtol=1e-6)
        assert not np.array_equal(a.vectorized().values, base.vectorized().values)
    later = stream(cache, augment=True)
    later.set_epoch(1)
    assert all(s.variant == (1 + index[s.scene.scene_id]) % 2 for s in later)


def test_batched_vectors_are_the_per_scene_vectors(cache: CacheSplit) -> None:
    """collate's one pass over a batch of stream samples gives the batch of the same samples
    with their vectors made by vectorize + apply_augmentation alone, augmented or not, mixed."""
    from ftgn.modeling.collate import sample_vectors
    from ftgn.pipeline.augment import apply_augmentation
    from ftgn.pipeline.vectors import vectorize

    samples = list(stream(cache, augment=True))[:7] + list(stream(cache))[:5]
    assert any(s.augment is not None for s in samples)
    assert any(s.augment is None for s in samples)
    made = []
    for s, got in zip(samples, sample_vectors(samples), strict=True):
        want = vectorize(s.scene)
        if s.augment is not None:
            want, _ = apply_augmentation(want, s.scene.future_xy, s.augment, s.min_vectors)
        np.testing.assert_array_equal(got.values, want.values)
        made.append(dataclasses.replace(s, vectors=want))
    config = ModelConfig()
    batched, per_scene = collate(samples, config), collate(made, config)
    for f in dataclasses.fields(per_scene):
        a, b = getattr(batched, f.name), getattr(per_scene, f.name)
        assert torch.equal(a, b) if isinstance(b, torch.Tensor) else a == b, f.name


def test_memory_is_bounded(cache: CacheSplit) -> None:
    s = ShardStream(open_cache(cache.root, "train"), seed=3, buffer_size=4)
    samples = list(s)
    assert s.stats.decodes == cache.num_shards
    assert s.stats.peak_decoded <= 2
    assert s.stats.peak_held <= 4 + max(i.num_scenes for i in cache.shards)
    assert all(x.scene.agent_xy.base is None for x in samples)  # detached from the shard


def test_collate_batches(cache: CacheSplit) -> None:
    loader = make_loader(
        stream(cache), batch_size=8, collate_fn=partial(collate, config=ModelConfig())
    )
    batches = list(loader)
    assert all(isinstance(b, Batch) for b in batches)
    assert [i for b in batches for i in b.scene_ids] == epoch_ids(cache)
    assert batches[0].variant.tolist() == [UNAUGMENTED] * 8


def test_rejects_bad_arguments(cache: CacheSplit) -> None:
    for kw in ({"rank": 2, "world_size": 2}, {"buffer_size": 0}, {"seed": -1}):
        with pytest.raises(ConfigError):
            stream(cache, **kw)


def test_package_docstring_example_runs(root: Path) -> None:
    """The loop in ``ftgn.modeling.data``'s docstring imports only names that exist, and runs."""
    doc = ftgn.modeling.data.__doc__ or ""
    example = textwrap.dedent(doc.split("::\n", 1)[1])
    names: dict[str, Any] = {"root": root, "seed": 7, "rank": 0, "world": 1, "batch_size": 4,
                             "num_workers": 0, "model_config": ModelConfig(), "checkpoint": None,
                             "epochs": 1}  # fmt: skip
    exec(compile(example, "ftgn.modeling.data docstring", "exec"), names)
    assert names["checkpoint"]["data"]["epoch"] == 0 and names["loader"].epoch == 1
    assert names["checkpoint"]["data"]["consumed"] == len(names["stream"])
    resumed = {**names, "checkpoint": {"data": {**names["checkpoint"]["data"], "consumed": 4}}}
    exec(compile(example, "ftgn.modeling.data docstring", "exec"), resumed)
    assert resumed["loader"].epoch == 1


_REFAULT = """
import sys
from pathlib import Path
import numpy as np
from ftgn.modeling.data.loader import keep_freed_memory
applied = keep_freed_memory() if sys.argv[1] == "keep" else False
def faults():
    return int(Path("/proc/self/stat").read_text().rsplit(")", 1)[1].split()[7])
def batch():  # a batch's worth of arrays, all freed at the end, as a loader worker's are
    arrays = [np.ones(1 << 18) for _ in range(8)]  # 8 x 2 MB
    return sum(float(a.sum()) for a in arrays)
batch(); batch()  # malloc's own thresholds settle
before = faults()
batch()
print(applied, faults() - before)
"""


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs Linux /proc")
def test_loader_workers_reuse_the_memory_a_batch_frees(cache: CacheSplit) -> None:
    import subprocess
    import sys

    from ftgn.modeling.data.loader import init_worker

    def run(mode: str) -> tuple[bool, int]:  # a fresh process: malloc's default state
        out = subprocess.run([sys.executable, "-c", _REFAULT, mode], capture_output=True,
                             text=True, check=True).stdout.split()  # fmt: skip
        return out[0] == "True", int(out[1])

    applied, kept_faults = run("keep")
    if not applied:
        pytest.skip("malloc is not glibc's: nothing to set")
    assert run("default")[1] > 2000  # 4,096 pages of 16 MB, handed back and faulted in again
    assert kept_faults < 200
    loader = make_loader(stream(cache), 4, num_workers=1)
    assert loader.worker_init_fn is init_worker
    assert make_loader(stream(cache), 4).worker_init_fn is None
