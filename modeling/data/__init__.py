"""Training data as a stream, one small iterator per module (the torchdata.nodes habit):

- :mod:`.plan`: the epoch order, a pure function of (seed, epoch, rank, world size) and the
  manifest's shard sizes (shards permuted, cut into rank blocks, a simulated shuffle buffer);
- :mod:`.stream`: :class:`ShardStream`, the ``IterableDataset`` that decodes one rank's shards and
  yields its samples in that order, from an explicit, resumable position (epoch, consumed);
- :mod:`.chunks`: the stream as batch-sized chunks, dealt round-robin to loader workers, so the
  batches are the same for any number of workers;
- :mod:`.loader`: :class:`StreamLoader` (:func:`make_loader`), the ``DataLoader`` that advances
  the position by each batch it hands out, so a checkpoint resumes mid-epoch exactly.

A training loop over one rank's share of a split::

    from functools import partial

    from ftgn.modeling.collate import collate
    from ftgn.modeling.data import ShardStream, make_loader
    from ftgn.pipeline.cache.read.split_reader import open_cache

    stream = ShardStream(open_cache(root, "train"), seed=seed, rank=rank, world_size=world)
    loader = make_loader(stream, batch_size, num_workers, partial(collate, config=model_config))
    if checkpoint is not None:
        loader.load_state_dict(checkpoint["data"])  # resume mid-epoch
    for epoch in range(loader.epoch, epochs):
        loader.set_epoch(epoch)  # a no-op for the resumed epoch: its position is kept
        for batch in loader:  # the remaining batches of the epoch
            checkpoint = {"data": loader.state_dict()}  # with the model's and optimizer's
"""

from ftgn.modeling.data.chunks import Chunks
from ftgn.modeling.data.loader import StreamLoader, make_loader
from ftgn.modeling.data.rank_plan import RankPlan, plan_epoch, shuffle_buffer_order
from ftgn.modeling.data.stream import UNAUGMENTED, ShardStream, StreamStats

__all__ = [
    "UNAUGMENTED", "Chunks", "RankPlan", "ShardStream", "StreamLoader", "StreamStats",
    "make_loader", "plan_epoch", "shuffle_buffer_order",
]  # fmt: skip
