"""``Chunks``: a stream as lists of ``chunk`` samples, the unit that loader workers share out.

Output positions are grouped in chunks (one chunk = one batch of :mod:`.loader`) and worker ``w``
of ``W`` yields chunks ``w, w + W, ...``. A ``DataLoader`` hands out its workers' results in that
same round-robin order, so the batches, and the scenes in them, are identical for any
``num_workers``.
"""

from __future__ import annotations

from collections.abc import Iterator

from torch.utils.data import IterableDataset

from ftgn.modeling.collate import Sample
from ftgn.modeling.data.stream import ShardStream, shared_position


class Chunks(IterableDataset[list[Sample]]):
    """The stream as lists of ``chunk`` samples: what ``StreamLoader``'s workers iterate."""

    def __init__(self, stream: ShardStream, chunk: int) -> None:
        self.stream, self.chunk = stream, chunk
        self.start = shared_position()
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
