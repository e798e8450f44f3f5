"""Engines that run ``build-cache`` shard tasks: the local process pool, or a Ray cluster.

An engine is a *runner* for :func:`ftgn.pipeline.cache.builder.driver.build_cache`
(:data:`~ftgn.pipeline.cache.builder.engines.Runner`): it takes the shard tasks still to build and
the worker spec, and yields one :class:`ShardResult` per task as each completes. Planning, resume
(reusing intact shards), the lock and the manifest stay in ``build_cache``; every engine builds
through the same :class:`~ftgn.pipeline.cache.builder.shard_worker.ShardWorker`, made the same way
(``worker_for(spec)``), so every engine writes the same bytes and refuses a task of another code
version alike.

:func:`run_ray` runs one Ray actor per worker. Each actor parses the vector maps once, in its
constructor, and then builds whole shards; Ray places the actors on the cluster's CPUs and the
driver hands each free actor the next task. Tasks carry file paths, not data: on a cluster the
raw files, the maps and the cache root must be visible at the same paths on every node (a shared
filesystem; see "Scaling out" in the README).
"""

from __future__ import annotations

import contextlib
import logging
import socket
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures.process import BrokenProcessPool
from functools import partial
from typing import Any

from ftgn.errors import CacheError, ConfigError, FtgnError, MapError
from ftgn.pipeline.cache.builder.planning import ShardTask, WorkerSpec
from ftgn.pipeline.cache.builder.shard_worker import ShardResult, run_task, worker_for
from ftgn.pipeline.cache.store.version_id import code_version
from ftgn.pipeline.parallel import completion_map

ENGINES = ("local", "ray")
RAY_INSTALL_HINT = "Ray is not installed; pip install 'ftgn[ray]' (or pip install 'ray[default]')"
ACTOR_RETRIES = 2
"""Restarts of a dead actor (node lost, OOM kill) and retries of its task: a shard task is
idempotent (temporary name, rename at the end), so running it again is safe."""
STOP_TIMEOUT_S = 300.0
"""How long a stopped build waits for the shards in flight before it kills their actors."""


Runner = Callable[[Sequence[ShardTask], int, WorkerSpec], Iterator[ShardResult]]
"""What ``build_cache(..., runner=...)`` takes: (tasks, workers, worker spec) → results in
completion order."""


def run_local(
    tasks: Sequence[ShardTask], workers: int, spec: WorkerSpec, *, in_process: bool | None = None
) -> Iterator[ShardResult]:
    """The local engine: shard tasks on a pool of worker processes on this machine, results in
    completion order. Each pool process makes its worker on its first task (the maps are
    parsed once per process) and checks every task's code version against its own, as a Ray
    actor does. ``in_process``: True runs them in this process, False on a pool of ``workers``
    processes (even one: the command line's ``--workers 1``), None (the library's default) in
    this process for ``workers <= 1``."""
    if in_process or (in_process is None and workers <= 1):
        for task in tasks:
            yield run_task(spec, task)
        return
    try:
        yield from completion_map(partial(run_task, spec), tasks, workers)
    except BrokenProcessPool:
        raise CacheError(
            "a worker process died (killed, or out of memory); rerun to resume"
        ) from None


def import_ray() -> Any:
    """The ``ray`` module, or a :class:`ConfigError` that says how to install it."""
    try:
        import ray
    except ImportError:
        raise ConfigError(RAY_INSTALL_HINT, field="engine") from None
    return ray


class ShardBuilder:
    """A Ray actor's body: the worker of its process, as a local pool process makes it."""

    def __init__(self, spec: WorkerSpec) -> None:
        self.worker = worker_for(spec)
        for city in self.worker.maps:  # parse every map now, once per actor process
            with contextlib.suppress(MapError):  # kept: that city's scenes are quarantined
                self.worker.maps[city]

    def describe(self) -> tuple[str, str]:
        """(host name, ftgn code version) of this actor's process."""
        return socket.gethostname(), self.worker.code_version

    def build(self, task: ShardTask) -> ShardResult:
        return self.worker.build(task)


def check_code_versions(found: Sequence[tuple[str, str]], expected: str) -> None:
    """A node whose ftgn differs from the driver's would write other bytes under the same
    version id: refuse the build, naming the nodes."""
    bad = sorted({host for host, code in found if code != expected})
    if bad:
        versions = sorted({code for _, code in found if code != expected})
        raise ConfigError(
            f"node(s) {', '.join(bad)} run ftgn code version {', '.join(versions)}, the driver "
            f"{expected}; install the same ftgn on every node",
            field="engine",
        )


def connect_ray(address: str | None, workers: int) -> tuple[Any, bool]:
    """(ray, started): attach to the cluster at ``address`` ("auto", "HOST:6379",
    "ray://HOST:10001"), or start a private local instance of ``workers`` CPUs when it is None.
    ``started`` says whether this call initialized Ray (and so should shut it down)."""
    ray = import_ray()
    if ray.is_initialized():
        return ray, False
    try:
        if address is None:  # a private instance: its notices (auth tokens, ports) are noise
            ray.init(address="local", num_cpus=max(workers, 1), include_dashboard=False,
                     logging_level=logging.ERROR, log_to_driver=False)  # fmt: skip
        else:
            ray.init(address=address, logging_level=logging.WARNING, log_to_driver=False)
    except ConnectionError as exc:
        raise ConfigError(f"cannot reach the Ray cluster at {address!r} ({exc})") from None
    return ray, True


def run_ray(
    tasks: Sequence[ShardTask], workers: int, spec: WorkerSpec, address: str | None = None,
    actors: int | None = None,
) -> Iterator[ShardResult]:  # fmt: skip
    """Run shard tasks on Ray actors; results in completion order.

    ``address``: None starts a local Ray instance of ``workers`` CPUs; otherwise the cluster to
    attach to (``"auto"`` finds the one ``ray start`` began on this node). ``actors``: how many
    actors (one CPU each); default ``workers``; 0 means one per CPU of the cluster. At most one
    actor per cluster CPU is started (an actor that cannot be placed would hold its tasks forever).
    An already initialized Ray (``ray.init`` by the caller) is used as it is and left running.
    """
    if not tasks:
        return
    ray, started = connect_ray(address, workers)
    try:
        cpus = max(int(ray.cluster_resources().get("CPU", 1)), 1)
        wanted = workers if actors is None else actors
        n = min(wanted if wanted > 0 else cpus, cpus, len(tasks))
        remote = ray.remote(num_cpus=1, max_restarts=ACTOR_RETRIES, max_task_retries=ACTOR_RETRIES)
        handles = [remote(ShardBuilder).remote(spec) for _ in range(n)]
        running: dict[Any, Any] = {}
        """In-flight task → its actor. Ray places the actors; this loop only hands each free
        actor the next task."""
        try:
            check_code_versions(ray.get([h.describe.remote() for h in handles]), code_version())
            todo, idle = list(reversed(tasks)), list(handles)
            while todo or running:
                while idle and todo:
                    actor = idle.pop()
                    running[actor.build.remote(todo.pop())] = actor
                (ref,), _ = ray.wait(list(running), num_returns=1)
                idle.append(running.pop(ref))
                yield ray.get(ref)
        except ray.exceptions.RayTaskError as exc:
            if isinstance(exc.cause, FtgnError):  # as the local engine raises it: one clear line
                raise exc.cause from None
            raise
        except ray.exceptions.RayActorError as exc:
            raise CacheError(
                f"a Ray worker died ({type(exc).__name__}: node lost, killed, out of memory, or "
                f"failed to start; restarted up to {ACTOR_RETRIES} times); see the Ray logs, then "
                "rerun to resume"
            ) from None
        finally:
            # Stopped early (an error, Ctrl-C, the consumer gone): let the shards in flight finish
            # first. A killed actor dies asynchronously and could still write into the version
            # folder while a rerun cleans it up.
            if running:
                ray.wait(list(running), num_returns=len(running), timeout=STOP_TIMEOUT_S)
            for h in handles:
                ray.kill(h)
    finally:
        if started:
            ray.shutdown()


def get_runner(engine: str, *, address: str | None = None, actors: int | None = None) -> Runner:
    """The runner for ``build_cache(..., runner=...)`` of an engine name (``ENGINES``)."""
    if engine == "local":
        if address is not None:
            raise ConfigError("--address is for --engine ray", field="address")
        return run_local
    if engine == "ray":
        import_ray()  # fail before planning (hashing every input) when Ray is missing
        return partial(run_ray, address=address, actors=actors)
    raise ConfigError(f"unknown engine {engine!r}; expected one of {', '.join(ENGINES)}")
