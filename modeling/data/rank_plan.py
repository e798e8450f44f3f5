"""The epoch planner: which scene one rank yields at each position of one epoch.

The order is a pure function of (seed, epoch, rank, world_size) and the manifest's shard sizes,
computed from counts alone, before anything is decoded:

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
   starts (how workers split it: :mod:`.chunks`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ftgn.pipeline.records import I64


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


def rank_size(total: int, world_size: int, *, drop_last: bool) -> int:
    """Samples per rank per epoch: ceil(total / world), or floor with ``drop_last``."""
    return total // world_size if drop_last else -(-total // world_size)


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
    n = rank_size(total, world_size, drop_last=drop_last)
    take = np.arange(rank * n, (rank + 1) * n) % max(total, 1)
    shard, local = shard[take], local[take].astype(np.int64)
    order = np.arange(n, dtype=np.int64)
    if shuffle:
        order = shuffle_buffer_order(n, buffer_size, np.random.default_rng([seed, epoch, 1, rank]))
    return RankPlan(epoch, shard, local, order, first[shard] + local)
