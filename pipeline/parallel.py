"""One ordered map over worker processes, for jobs whose items are independent (the generators).

The results come back in the order of the items, so what a caller writes from them is the same
bytes for any number of workers.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from typing import TypeVar

T = TypeVar("T")
R = TypeVar("R")


def ordered_map(
    fn: Callable[[T], R], items: Iterable[T], workers: int = 1, *, chunksize: int = 16
) -> Iterator[R]:
    """``map(fn, items)``, on ``workers`` spawned processes when above 1 (``fn`` and the items
    must pickle); in this process otherwise."""
    if workers <= 1:
        yield from map(fn, items)
        return
    # spawn: polars and pyarrow keep thread pools that do not survive fork.
    with ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn")) as pool:
        yield from pool.map(fn, items, chunksize=chunksize)
