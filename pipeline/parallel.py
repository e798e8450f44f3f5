"""The one process-pool helper: worker processes started by ``spawn`` (polars, pyarrow and zarr
keep thread pools that do not survive ``fork``), with the results in item order
(:func:`ordered_map`, the generators: what a caller writes is the same bytes for any number of
workers) or in completion order (:func:`completion_map`, the cache build's local engine).
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from contextlib import contextmanager
from multiprocessing import get_context
from typing import TypeVar

T = TypeVar("T")
R = TypeVar("R")


@contextmanager
def _main_not_reimported() -> Iterator[None]:
    """Spawned workers started in this block do not import the parent's ``__main__`` script
    again (multiprocessing does, before a worker unpickles its first task): for the
    ``ftgn-prep`` script that is the whole command line, and a user's script without a
    ``__main__`` guard would run its job again in every worker. A task is ftgn's own function
    and records, so a worker needs nothing from the script. Put back when the block ends."""
    main = sys.modules.get("__main__")
    path = getattr(main, "__file__", None)
    if main is None or path is None or getattr(main, "__spec__", None) is not None:
        yield  # not a script run by path (``python -m``, an interpreter): left as it is
        return
    del main.__file__
    try:
        yield
    finally:
        main.__file__ = path


def spawn_pool(workers: int) -> ProcessPoolExecutor:
    """A pool of ``workers`` (at least one) spawned processes."""
    return ProcessPoolExecutor(max_workers=max(workers, 1), mp_context=get_context("spawn"))


def ordered_map(
    fn: Callable[[T], R], items: Iterable[T], workers: int = 1, *, chunksize: int = 16
) -> Iterator[R]:
    """``map(fn, items)``, on ``workers`` spawned processes when above 1 (``fn`` and the items
    must pickle); in this process otherwise."""
    if workers <= 1:
        yield from map(fn, items)
        return
    with spawn_pool(workers) as pool:
        with _main_not_reimported():  # the workers start with the first chunk
            results = pool.map(fn, items, chunksize=chunksize)
        yield from results


def completion_map(fn: Callable[[T], R], items: Iterable[T], workers: int) -> Iterator[R]:
    """``fn`` over every item on ``workers`` spawned processes, each result as it completes.
    A dead worker raises ``BrokenProcessPool``; when the consumer stops early (an error, a
    closed generator) no further item starts."""
    with spawn_pool(workers) as pool:
        with _main_not_reimported():  # the workers start at the first submit
            pending: set[Future[R]] = {pool.submit(fn, item) for item in items}
        try:
            while pending:
                done, pending = wait(pending, return_when=FIRST_COMPLETED)
                for fut in done:
                    yield fut.result()
        finally:
            for fut in pending:
                fut.cancel()
