"""``StreamLoader``: the ``DataLoader`` over a :class:`ShardStream` that counts what was consumed.

Each ``iter()`` copies the stream's position into the chunks' shared start (so persistent workers
begin where the consumer is, and never see the position it advances while they run), then yields
the remaining batches of the epoch, advancing the stream by each batch it hands out; an exhausted
epoch moves the stream to the next.
"""

from __future__ import annotations

import ctypes
import signal
from collections.abc import Callable, Iterator
from typing import Any

from torch.utils.data import DataLoader

from ftgn.errors import ConfigError
from ftgn.modeling.collate import Sample
from ftgn.modeling.data.chunks import Chunks
from ftgn.modeling.data.stream import ShardStream


def _as_list(samples: list[Sample]) -> list[Sample]:
    return samples


_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3  # glibc's mallopt parameters (malloc.h)
WORKER_MMAP_THRESHOLD = 32 << 20
"""Allocations below this come from a worker's heap (glibc's largest accepted value)."""
WORKER_TRIM_THRESHOLD = 512 << 20
"""A worker's heap gives memory back to the system only when this much is free at its top."""


def keep_freed_memory() -> bool:
    """Make glibc's malloc in this process reuse the memory a batch frees for the next batch
    instead of handing it back to the system (what :func:`init_worker` does in a worker).

    A worker frees all of a batch's arrays once they are copied into shared memory; by
    default malloc unmaps the large ones and trims the heap, and the next batch faults every
    page in again (a dense batch: ~1,300 page faults a batch besides the 860 of its shared
    block, ~4 us each on a VM). The worker's peak memory is unchanged; it keeps it. Returns
    whether malloc took the settings (False off glibc, where nothing changes)."""
    try:
        mallopt = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes, mallopt.restype = [ctypes.c_int, ctypes.c_int], ctypes.c_int
    return bool(
        mallopt(_M_MMAP_THRESHOLD, WORKER_MMAP_THRESHOLD)
        and mallopt(_M_TRIM_THRESHOLD, WORKER_TRIM_THRESHOLD)
    )


def init_worker(_worker_id: int) -> None:
    """The loader's ``worker_init_fn``: see :func:`keep_freed_memory`; and Ctrl-C is the main
    process's to handle: a terminal sends SIGINT to the whole process group, and a worker that
    died of it would fail the batch the main process waits for before it can save and stop."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    keep_freed_memory()


class StreamLoader(DataLoader[Any]):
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
        chunks = Chunks(stream, batch_size)
        super().__init__(
            chunks, batch_size=None, collate_fn=collate_fn or _as_list, num_workers=num_workers,
            persistent_workers=workers, prefetch_factor=prefetch_factor if workers else None,
            multiprocessing_context=multiprocessing_context if workers else None,
            worker_init_fn=init_worker if workers else None,
        )  # fmt: skip
        self.stream = stream
        self.chunk = batch_size
        self._chunks = chunks

    def __iter__(self) -> Iterator[Any]:  # type: ignore[override]  # a generator, not DataLoader's iterator class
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
        """The epoch the next batch belongs to (the stream's)."""
        return self.stream.epoch

    def set_epoch(self, epoch: int) -> None:
        """Start ``epoch`` (a no-op for the epoch a resumed position is in)."""
        self.stream.set_epoch(epoch)

    def state_dict(self) -> dict[str, Any]:
        """The position after the last batch handed out: save it with the model's state."""
        return self.stream.state_dict()

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Resume at a saved position: the next batch is the one after it."""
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
