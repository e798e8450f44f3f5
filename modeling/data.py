"""Training data as a stream: :class:`ShardStream` (an ``IterableDataset`` over a cache split)
and :class:`StreamLoader` (the ``DataLoader`` that counts what the training loop consumed).

The order of one epoch is a pure function of (seed, epoch, rank, world_size) and the manifest's
shard sizes; it is computed from counts alone, before anything is decoded:

1. **Shards.** The split's shards are permuted with a generator seeded by (seed, epoch); their
   scenes, concatenated in that order, are the *epoch order* (E = total scenes).
2. **Ranks.** The epoch order is cut into ``world_size`` contiguous blocks of ``n`` scenes, so a
   rank reads whole shards except at its two ends. ``n = ceil(E / world)`` by default: the last
   block is padded by repeating the first scenes of the epoch order (as ``DistributedSampler``
   pads), so the ranks are disjoint apart from those ``n * world - E < world`` repeats and cover
   the epoch. With ``drop_last=True``, ``n = floor(E / world)`` and the tail is dropped instead.
3. **Shuffle buffer.** A rank's block (its *source* list) streams through a shuffle buffer of
   ``buffer_size`` slots seeded by (seed, epoch, rank): fill the buffer, then for each further
   scene yield a random slot and put the scene in its place, then drain the buffer in random
   order. The buffer is simulated on indices, so the rank's yield order is fixed before any worker
   starts.
4. **Workers.** Output positions are grouped in chunks (one chunk = one batch in
   :class:`StreamLoader`, one sample when the stream is iterated directly) and worker ``w`` of
   ``W`` yields chunks ``w, w + W, ...``. A ``DataLoader`` hands out workers' results in that same
   round-robin order, so the batches, and the scenes in them, are identical for any
   ``num_workers``.

Memory: a worker reads its rank's source list shard by shard (each shard decoded once per epoch;
decoded shards alive at once: the cache's LRU, 2 by default) and keeps only the scenes that it still
has to yield, as copies detached from the shard: at most ``buffer_size + scenes_per_shard`` scenes.
Every worker reads every shard of its rank, since its chunks interleave with the other workers'.

Resume: the position (epoch, consumed) is explicit state, advanced by the consumer:
:class:`StreamLoader` counts each batch as consumed when it hands it out and moves to the next
epoch when one is exhausted. At each ``iter()`` it copies the position into a small shared-memory
tensor that the (persistent) workers read, so they see ``set_epoch`` and ``load_state_dict`` made
in the main process and never the position it advances while they run. A state saved with one
world size is refused by a stream of another (:class:`~ftgn.errors.ConfigError`): the
per-rank orders differ, so "the remaining samples" is not defined; start a new epoch instead.
A training loop::

    stream = ShardStream(open_cache(root, "train"), seed=seed, rank=rank, world_size=world)
    loader = make_loader(stream, batch_size, num_workers, partial(collate, config=model_config))
    loader.load_state_dict(checkpoint["data"])  # when resuming
    for epoch in range(loader.epoch, epochs):
        loader.set_epoch(epoch)  # a no-op for the resumed epoch: its position is kept
        for batch in loader:  # the remaining batches of the epoch
            ...  # checkpoint["data"] = loader.state_dict()
"""

from __future__ import annotations

import dataclasses
import weakref
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from torch.utils.data import DataLoader, IterableDataset, get_worker_info

from ftgn.errors import ConfigError, VersionMismatchError
from ftgn.modeling.collate import Sample
from ftgn.pipeline.augment import AugmentParams, apply_augmentation
from ftgn.pipeline.cache.reader import CacheSplit
from ftgn.pipeline.cache.shard import ShardData
from ftgn.pipeline.records import I64, SceneRecord
from ftgn.pipeline.vectors import vectorize

UNAUGMENTED = -1
"""``Sample.variant`` of a scene yielded without augmentation."""
_Held = tuple[SceneRecord, int, AugmentParams | None]
"""A scene waiting for its output position: (detached scene, variant, augmentation or None)."""
_ORDER_KEYS = ("seed", "shuffle", "buffer_size", "drop_last", "augment", "num_samples")


@dataclass(frozen=True, eq=False)
class RankPlan:
    """What one rank yields in one epoch (n samples), computed from shard counts only."""

    epoch: int
    source_shard: I64
    """(n,) shard of each source position: the rank's block of the epoch order."""
    source_local: I64
    """(n,) scene index within that shard."""
    order: I64
    """(n,) source position yielded at each output position (a permutation of 0..n-1)."""
    scene_index: I64
    """(n,) split-global scene index of each *source* position."""

    def __len__(self) -> int:
        return int(self.order.shape[0])

    def yielded_scene_index(self) -> I64:
        """(n,) split-global scene index of each output position, in yield order."""
        return self.scene_index[self.order]


def shuffle_buffer_order(n: int, buffer_size: int, rng: np.random.Generator) -> I64:
    """(n,) source position of each output of a ``buffer_size``-slot shuffle buffer."""
    size = min(buffer_size, n)
    if size <= 1:
        return np.arange(n, dtype=np.int64)
    out = np.empty(n, np.int64)
    buf = list(range(size))
    for t, j in enumerate(rng.integers(0, size, size=n - size).tolist()):
        out[t] = buf[j]
        buf[j] = size + t
    out[n - size :] = np.asarray(buf, np.int64)[rng.permutation(size)]
    return out


def plan_epoch(
    counts: list[int], *, seed: int, epoch: int, rank: int, world_size: int, shuffle: bool,
    buffer_size: int, drop_last: bool,
) -> RankPlan:  # fmt: skip
    """The rank's plan for one epoch (see the module docstring); ``counts``: scenes per shard."""
    sizes = np.asarray(counts, np.int64)
    first = np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(np.int64)
    perm = np.arange(sizes.shape[0])
    if shuffle:
        perm = np.random.default_rng([seed, epoch, 0]).permutation(sizes.shape[0])
    shard = np.repeat(perm, sizes[perm]).astype(np.int64)
    local = np.arange(shard.shape[0]) - np.repeat(np.cumsum(sizes[perm]) - sizes[perm], sizes[perm])
    total = int(shard.shape[0])
    n = total // world_size if drop_last else -(-total // world_size)
    take = np.arange(rank * n, (rank + 1) * n) % max(total, 1)
    shard, local = shard[take], local[take].astype(np.int64)
    order = np.arange(n, dtype=np.int64)
    if shuffle:
        order = shuffle_buffer_order(n, buffer_size, np.random.default_rng([seed, epoch, 1, rank]))
    return RankPlan(epoch, shard, local, order, first[shard] + local)


def _detach(scene: SceneRecord) -> SceneRecord:
    """A copy that owns its arrays, so that holding it does not keep a decoded shard alive."""
    arrays = {
        f.name: np.array(getattr(scene, f.name))
        for f in dataclasses.fields(scene)
        if isinstance(getattr(scene, f.name), np.ndarray)
    }
    return dataclasses.replace(scene, **arrays)


@dataclass
class StreamStats:
    """Counters of the process that iterates the stream (tests and diagnostics)."""

    decodes: int = 0
    peak_decoded: int = 0
    """Most decoded shards alive at once (weak references, so LRU entries count too)."""
    peak_held: int = 0
    """Most detached scenes held at once, waiting for their output position."""


class ShardStream(IterableDataset[Sample]):
    """Samples of one cache split for one rank, in the epoch order of the module docstring.

    Iterating yields the samples of the current epoch from position ``consumed`` on; it never moves
    the position itself: the consumer calls :meth:`advance` (``StreamLoader`` does). Unaugmented
    samples have ``variant == UNAUGMENTED`` (-1); with ``augment=True`` and a cache with K > 0
    variants, scene i in epoch e gets variant ``(e + i) % K`` (i: its index in the split).
    A plain ``DataLoader(stream, batch_size=None, num_workers=W)`` also yields the same sequence
    for any W, as long as nothing advances the stream during the iteration.
    """

    def __init__(
        self, cache: CacheSplit, *, seed: int, rank: int = 0, world_size: int = 1,
        shuffle: bool = True, buffer_size: int = 256, augment: bool = False,
        drop_last: bool = False,
    ) -> None:  # fmt: skip
        if world_size < 1 or not 0 <= rank < world_size:
            raise ConfigError(f"need 0 <= rank < world_size, got rank={rank}, world={world_size}")
        if seed < 0:
            raise ConfigError(f"seed must be >= 0, got {seed}", field="seed")
        if buffer_size < 1:
            raise ConfigError(f"buffer_size must be >= 1, got {buffer_size}", field="buffer_size")
        self.cache = cache
        self.seed, self.rank, self.world_size = seed, rank, world_size
        self.shuffle, self.buffer_size, self.drop_last = shuffle, buffer_size, drop_last
        self.augment = augment
        self.variants = cache.num_variants if augment else 0
        aug = cache.manifest["config"].get("augment", {})
        self._min_vectors = int(aug.get("min_vectors_for_offset", 3))
        self._counts = [s.num_scenes for s in cache.shards]
        total = sum(self._counts)
        self._len = total // world_size if drop_last else -(-total // world_size)
        self._cursor = torch.zeros(2, dtype=torch.int64).share_memory_()
        """[epoch, consumed], shared with (persistent) DataLoader workers."""
        self._plan: RankPlan | None = None
        self.stats = StreamStats()
        self._live: weakref.WeakSet[ShardData] = weakref.WeakSet()

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["_plan"], state["_live"] = None, None
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._live = weakref.WeakSet()

    # -- position ------------------------------------------------------------------------------
    @property
    def epoch(self) -> int:
        return int(self._cursor[0])

    @property
    def consumed(self) -> int:
        """Samples of the current epoch already handed to the consumer by this rank."""
        return int(self._cursor[1])

    def __len__(self) -> int:
        """Samples per rank per epoch: ceil(total / world), or floor with ``drop_last``."""
        return self._len

    def set_epoch(self, epoch: int) -> None:
        """Start ``epoch`` from its beginning; a no-op when already in ``epoch`` (a resume)."""
        if epoch < 0:
            raise ConfigError(f"epoch must be >= 0, got {epoch}")
        if epoch != self.epoch:
            self._cursor[0], self._cursor[1] = epoch, 0

    def advance(self, n: int) -> None:
        """Count ``n`` more samples of this epoch as consumed."""
        if n < 0 or self.consumed + n > self._len:
            raise ConfigError(f"cannot advance by {n}: {self.consumed} of {self._len} consumed")
        self._cursor[1] += n

    def state_dict(self) -> dict[str, Any]:
        return {
            "epoch": self.epoch, "consumed": self.consumed, "seed": self.seed,
            "world_size": self.world_size, "rank": self.rank, "shuffle": self.shuffle,
            "buffer_size": self.buffer_size, "drop_last": self.drop_last,
            "augment": self.augment, "num_samples": self._len,
            "version_id": self.cache.version_id,
        }  # fmt: skip

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Resume at ``state``'s (epoch, consumed); refuse a state of another order or dataset."""
        if state["world_size"] != self.world_size or state["rank"] != self.rank:
            raise ConfigError(
                f"data state of rank {state['rank']}/{state['world_size']} cannot resume rank "
                f"{self.rank}/{self.world_size}: per-rank orders depend on the world size; "
                "start the next epoch instead"
            )
        if state.get("version_id", self.cache.version_id) != self.cache.version_id:
            raise VersionMismatchError(
                f"data state is of dataset version {state['version_id']}, "
                f"this stream reads {self.cache.version_id}"
            )
        mine = self.state_dict()
        for key in _ORDER_KEYS:
            if key in state and state[key] != mine[key]:
                raise ConfigError(f"data state has {key}={state[key]!r}, stream has {mine[key]!r}")
        if not 0 <= int(state["consumed"]) <= self._len or int(state["epoch"]) < 0:
            raise ConfigError(f"data state position {state['epoch']}/{state['consumed']} invalid")
        self._cursor[0], self._cursor[1] = int(state["epoch"]), int(state["consumed"])

    # -- iteration -----------------------------------------------------------------------------
    def plan(self, epoch: int | None = None) -> RankPlan:
        """This rank's plan for ``epoch`` (default: the current one); cached per epoch."""
        epoch = self.epoch if epoch is None else epoch
        if self._plan is None or self._plan.epoch != epoch:
            self._plan = plan_epoch(
                self._counts, seed=self.seed, epoch=epoch, rank=self.rank,
                world_size=self.world_size, shuffle=self.shuffle, buffer_size=self.buffer_size,
                drop_last=self.drop_last,
            )  # fmt: skip
        return self._plan

    def __iter__(self) -> Iterator[Sample]:
        return self.iter_chunks(1)

    def iter_chunks(
        self, chunk: int, *, epoch: int | None = None, start: int | None = None
    ) -> Iterator[Sample]:
        """This worker's chunks of epoch ``epoch`` from position ``start`` (default: the stream's
        position), counting chunks from ``start``; outside a DataLoader, every sample."""
        info = get_worker_info()
        worker, workers = (0, 1) if info is None else (info.id, info.num_workers)
        epoch = self.epoch if epoch is None else epoch
        start = self.consumed if start is None else start
        plan = self.plan(epoch)
        pos = np.arange(start, len(plan))
        pos = pos[((pos - start) // chunk) % workers == worker]
        return self._stream(plan, pos)

    def _stream(self, plan: RankPlan, positions: I64) -> Iterator[Sample]:
        wanted = plan.order[positions]
        needed = np.zeros(len(plan), np.bool_)
        needed[wanted] = True
        cuts = (np.flatnonzero(np.diff(plan.source_shard)) + 1).tolist()
        runs = iter(zip([0, *cuts], [*cuts, len(plan)], strict=True))
        held: dict[int, _Held] = {}
        for src in wanted.tolist():
            while src not in held:
                a, b = next(runs)
                if needed[a:b].any():
                    self._load(plan, a, b, needed, held)
            yield self._sample(*held.pop(src))

    def _load(
        self, plan: RankPlan, a: int, b: int, needed: np.ndarray,
        held: dict[int, _Held],
    ) -> None:  # fmt: skip
        """Decode the shard of source run [a, b) and keep the scenes this worker still needs."""
        data = self.cache.read_shard(int(plan.source_shard[a]))
        self._live.add(data)
        self.stats.decodes += 1
        self.stats.peak_decoded = max(self.stats.peak_decoded, len(self._live))
        for q in (np.flatnonzero(needed[a:b]) + a).tolist():
            k, variant, params = int(plan.source_local[q]), UNAUGMENTED, None
            if self.variants:
                variant = (plan.epoch + int(plan.scene_index[q])) % self.variants
                scale, offsets = data.augmentation(k, variant)
                params = AugmentParams(scale=scale, offsets=offsets.copy())
            held[q] = (_detach(data.scene(k, self.cache.split)), variant, params)
        self.stats.peak_held = max(self.stats.peak_held, len(held))

    def _sample(self, scene: SceneRecord, variant: int, params: AugmentParams | None) -> Sample:
        """Vectorize, then apply variant ``variant`` (labels scaled too) when there is one."""
        vectors, future = vectorize(scene), scene.future_xy
        if params is not None:
            vectors, future = apply_augmentation(vectors, future, params, self._min_vectors)
        return Sample(scene=scene, vectors=vectors, future_xy=future, variant=variant)


class _Chunks(IterableDataset[list[Sample]]):
    """The stream as lists of ``chunk`` samples: what ``StreamLoader``'s workers iterate."""

    def __init__(self, stream: ShardStream, chunk: int) -> None:
        self.stream, self.chunk = stream, chunk
        self.start = torch.zeros(2, dtype=torch.int64).share_memory_()
        """[epoch, consumed] when the loader's current iteration began. Workers read this, not the
        stream's live position, which the main process advances while they still start up."""

    def __len__(self) -> int:
        return -(-len(self.stream) // self.chunk)

    def __iter__(self) -> Iterator[list[Sample]]:
        batch: list[Sample] = []
        epoch, start = (int(v) for v in self.start)
        for sample in self.stream.iter_chunks(self.chunk, epoch=epoch, start=start):
            batch.append(sample)
            if len(batch) == self.chunk:
                yield batch
                batch = []
        if batch:
            yield batch


def _as_list(samples: list[Sample]) -> list[Sample]:
    return samples


class StreamLoader(DataLoader):  # type: ignore[type-arg]
    """A ``DataLoader`` over a :class:`ShardStream` that tracks the stream's position.

    Each ``iter()`` yields the remaining batches of the current epoch (``len(self)`` batches for a
    whole one); a batch counts as consumed when it is handed out, and an exhausted epoch moves the
    stream to the next. ``state_dict`` / ``load_state_dict`` / ``set_epoch`` are the stream's.
    """

    def __init__(
        self, stream: ShardStream, *, batch_size: int, num_workers: int = 0,
        collate_fn: Callable[[list[Sample]], Any] | None = None, prefetch_factor: int = 2,
        multiprocessing_context: str = "fork",
    ) -> None:  # fmt: skip
        if batch_size < 1 or num_workers < 0:
            raise ConfigError(f"need batch_size >= 1 and num_workers >= 0, got "
                              f"{batch_size} and {num_workers}")  # fmt: skip
        workers = num_workers > 0
        super().__init__(
            _Chunks(stream, batch_size), batch_size=None,
            collate_fn=collate_fn or _as_list, num_workers=num_workers,
            persistent_workers=workers, prefetch_factor=prefetch_factor if workers else None,
            multiprocessing_context=multiprocessing_context if workers else None,
        )  # fmt: skip
        self.stream = stream
        self.chunk = batch_size
        self._chunks: _Chunks = self.dataset  # type: ignore[assignment]

    def __iter__(self) -> Iterator[Any]:  # type: ignore[override]
        stream = self.stream
        epoch = stream.epoch
        self._chunks.start[0], self._chunks.start[1] = epoch, stream.consumed
        for batch in super().__iter__():
            stream.advance(min(self.chunk, len(stream) - stream.consumed))
            yield batch
        if stream.epoch == epoch:
            stream.set_epoch(epoch + 1)

    @property
    def epoch(self) -> int:
        return self.stream.epoch

    def set_epoch(self, epoch: int) -> None:
        self.stream.set_epoch(epoch)

    def state_dict(self) -> dict[str, Any]:
        return self.stream.state_dict()

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.stream.load_state_dict(state)


def make_loader(
    stream: ShardStream, batch_size: int, num_workers: int = 0,
    collate_fn: Callable[[list[Sample]], Any] | None = None, *, prefetch_factor: int = 2,
    multiprocessing_context: str = "fork",
) -> StreamLoader:  # fmt: skip
    """A :class:`StreamLoader`: persistent workers, batches identical for any ``num_workers``."""
    return StreamLoader(
        stream, batch_size=batch_size, num_workers=num_workers, collate_fn=collate_fn,
        prefetch_factor=prefetch_factor, multiprocessing_context=multiprocessing_context,
    )  # fmt: skip
