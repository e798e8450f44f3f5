"""``ShardStream``: the samples of one cache split for one rank, in the order of :mod:`.plan`.

Memory: a worker reads its rank's source list shard by shard (each shard decoded once per epoch;
decoded shards alive at once: the cache's LRU, 2 by default) and keeps only the scenes that it still
has to yield, as copies detached from the shard: at most ``buffer_size + scenes_per_shard`` scenes.
Every worker reads every shard of its rank, since its chunks interleave with the other workers'.

Resume: the position (epoch, consumed) is explicit state, advanced by the consumer (the loader of
:mod:`.loader` counts each batch it hands out). It lives in a small shared-memory tensor, so
``set_epoch`` and ``load_state_dict`` made in the main process reach persistent workers. A state
saved with one world size is refused by a stream of another (:class:`~ftgn.errors.ConfigError`):
the per-rank orders differ, so "the remaining samples" is not defined; start a new epoch instead.
"""

from __future__ import annotations

import weakref
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt
import torch
from torch.utils.data import IterableDataset, get_worker_info

from ftgn.errors import ConfigError, VersionMismatchError
from ftgn.modeling.collate import Sample
from ftgn.modeling.data.rank_plan import RankPlan, plan_epoch, rank_size
from ftgn.pipeline.augment import AugmentParams
from ftgn.pipeline.cache.read.split_reader import CacheSplit
from ftgn.pipeline.cache.store.shard_decode import ShardData
from ftgn.pipeline.records import I64, SceneRecord

UNAUGMENTED = -1
"""``Sample.variant`` of a scene yielded without augmentation."""
_Held = tuple[SceneRecord, int, AugmentParams | None]
"""A scene waiting for its output position: (detached scene, variant, augmentation or None)."""
_ORDER_KEYS = ("seed", "shuffle", "buffer_size", "drop_last", "augment", "num_samples")


def shared_position() -> torch.Tensor:
    """A (2,) int64 [epoch, consumed] in shared memory, so forked workers see the parent's."""
    position = torch.zeros(2, dtype=torch.int64)
    position.share_memory_()  # type: ignore[no-untyped-call]  # untyped in torch's stubs
    return position


@dataclass
class StreamStats:
    """Counters of the process that iterates the stream (tests and diagnostics)."""

    decodes: int = 0
    peak_decoded: int = 0
    """Most decoded shards alive at once (weak references, so LRU entries count too)."""
    peak_held: int = 0
    """Most detached scenes held at once, waiting for their output position."""


class ShardStream(IterableDataset[Sample]):
    """Samples of one cache split for one rank, in the epoch order of :mod:`.plan`.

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
        self._min_vectors = cache.config.augment.min_vectors_for_offset
        self._counts = [s.num_scenes for s in cache.shards]
        self._len = rank_size(sum(self._counts), world_size, drop_last=drop_last)
        self._cursor = shared_position()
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
        """The epoch whose order the stream yields."""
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

    def resume_at_next_epoch(self, state: dict[str, Any]) -> None:
        """Continue a run whose saved position ``state`` this stream cannot resume exactly (another
        world size or dataset version): at the start of the next epoch not yet begun."""
        self.set_epoch(int(state["epoch"]) + (1 if state["consumed"] else 0))

    def advance(self, n: int) -> None:
        """Count ``n`` more samples of this epoch as consumed."""
        if n < 0 or self.consumed + n > self._len:
            raise ConfigError(f"cannot advance by {n}: {self.consumed} of {self._len} consumed")
        self._cursor[1] += n

    def state_dict(self) -> dict[str, Any]:
        """(epoch, samples consumed): enough to resume the same order exactly."""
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
        position), counting chunks from ``start``; outside a DataLoader, every sample. Worker
        ``w`` of ``W`` yields chunks ``w, w + W, ...`` (see :mod:`.chunks`)."""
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
        self, plan: RankPlan, a: int, b: int, needed: npt.NDArray[np.bool_],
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
            held[q] = (data.scene(k, self.cache.split, detached=True), variant, params)
        self.stats.peak_held = max(self.stats.peak_held, len(held))

    def _sample(self, scene: SceneRecord, variant: int, params: AugmentParams | None) -> Sample:
        """The scene with variant ``variant``'s parameters (labels scaled here); its vectors are
        made, and augmented, by ``collate`` for the whole batch at once."""
        future = scene.future_xy
        if params is not None:
            future = (future * np.float32(params.scale)).astype(np.float32)
        return Sample(scene=scene, vectors=None, future_xy=future, variant=variant,
                      augment=params, min_vectors=self._min_vectors)  # fmt: skip
