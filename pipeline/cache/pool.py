"""The local engine: shard tasks on a pool of worker processes on this machine.

Each pool process makes its worker on its first task (``worker.worker_for``: the maps are parsed
once per process) and checks every task's code version against its own, as a Ray actor does. With
one worker the tasks run in this process.
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from contextlib import contextmanager
from multiprocessing import get_context

from ftgn.errors import CacheError
from ftgn.pipeline.cache.plan import ShardTask, WorkerSpec
from ftgn.pipeline.cache.worker import ShardResult, run_task

Runner = Callable[[Sequence[ShardTask], int, WorkerSpec], Iterator[ShardResult]]
"""What ``build_cache(..., runner=...)`` takes: (tasks, workers, worker spec) → results in
completion order."""


@contextmanager
def _main_not_reimported() -> Iterator[None]:
    """Spawned workers started in this block do not import the parent's ``__main__`` script
    again (multiprocessing does, before a worker unpickles its first task): for the
    ``ftgn-prep`` script that is the whole command line, and a user's script without a
    ``__main__`` guard would run its build again in every worker. A task is ftgn's own function
    and records, so a worker needs nothing from the script."""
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


def run_local(
    tasks: Sequence[ShardTask], workers: int, spec: WorkerSpec, *, in_process: bool | None = None
) -> Iterator[ShardResult]:
    """Run shard tasks on a local process pool; results in completion order. ``in_process``:
    True runs them in this process, False on a pool of ``workers`` processes (even one: the
    command line's ``--workers 1``), None (the library's default) in this process for
    ``workers <= 1``."""
    if in_process or (in_process is None and workers <= 1):
        for task in tasks:
            yield run_task(spec, task)
        return
    # spawn: polars and zarr keep thread pools that do not survive fork.
    with ProcessPoolExecutor(max_workers=max(workers, 1), mp_context=get_context("spawn")) as pool:
        with _main_not_reimported():  # the workers start at the first submit
            pending: set[Future[ShardResult]] = {pool.submit(run_task, spec, t) for t in tasks}
        try:
            while pending:
                done, pending = wait(pending, return_when=FIRST_COMPLETED)
                for fut in done:
                    try:
                        result = fut.result()
                    except BrokenProcessPool:
                        raise CacheError(
                            "a worker process died (killed, or out of memory); rerun to resume"
                        ) from None
                    yield result
        finally:  # stopped early (an error, the consumer gone): start no further task
            for fut in pending:
                fut.cancel()
