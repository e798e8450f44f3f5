"""``build-cache``: raw Argoverse files → shards of one dataset version, in parallel, resumably.

The orchestrator, top to bottom: plan (hash the inputs, derive the version id, cut the splits into
shard tasks; ``planning.py``), explain how this version differs from the previous one, take the
version's lock (``store/lock.py``), keep every finished shard whose checksums still verify, run the
rest on an engine (``engines.py``; each shard is built whole by one ``shard_worker.py`` worker, so
any worker count gives the same bytes), then write the scene index (``index/scene_index.py``), the
quarantine, the manifest and ``LATEST`` (``store/manifest.py``). Bad input files are quarantined
with their reason; the build goes on. The index is derived from the shards and the inputs, so it is
not part of the version id.
"""

from __future__ import annotations

import shutil
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from ftgn.errors import CacheError, VersionMismatchError
from ftgn.pipeline.cache.builder.engines import Runner, run_local
from ftgn.pipeline.cache.builder.planning import BuildPlan, plan_build
from ftgn.pipeline.cache.builder.shard_worker import ShardResult, finished_shard
from ftgn.pipeline.cache.index.scene_index import build_index, intact_index
from ftgn.pipeline.cache.store import manifest as mf
from ftgn.pipeline.cache.store.backends import LocalStore
from ftgn.pipeline.cache.store.lock import LOCK_FILE, BuildLock
from ftgn.pipeline.config import CacheConfig


@dataclass(kw_only=True)
class BuildReport:
    """What a build did: the version it built or confirmed, its shards' results, timing."""

    version_root: Path
    version_id: str
    results: list[ShardResult] = field(default_factory=list)
    previous: list[str] = field(default_factory=list)
    """Why an older version under the same root was not reused."""
    up_to_date: bool = False
    seconds: float = 0.0

    @property
    def scenes(self) -> int:
        """Scenes in the shards built or kept."""
        return sum(r.num_scenes for r in self.results)

    @property
    def quarantined(self) -> list[dict[str, str]]:
        """One entry per quarantined input file: its path and the reason."""
        return [q for r in self.results for q in r.quarantine]


def build_cache(
    raw: Path,
    maps_dir: Path | None,
    out_root: Path,
    *,
    splits: Sequence[str] | None = None,
    workers: int = 1,
    config: CacheConfig,
    refuse_new_version: bool = False,
    on_plan: Callable[[BuildPlan, list[str]], None] | None = None,
    on_shard: Callable[[ShardResult], None] | None = None,
    runner: Runner = run_local,
) -> BuildReport:
    """Build (or resume, or confirm) the dataset version that these inputs and config define."""
    t0 = time.perf_counter()
    plan = plan_build(raw, maps_dir, Path(out_root), splits, config, workers)
    previous = previous_versions(plan, refuse_new_version=refuse_new_version)
    report = BuildReport(
        version_root=plan.version_root, version_id=plan.version_id, previous=previous
    )
    if on_plan:
        on_plan(plan, previous)

    def record(result: ShardResult) -> None:
        report.results.append(result)
        if on_shard:
            on_shard(result)

    with BuildLock(plan.version_root):
        remove_leftovers(plan)
        todo = []
        for task in plan.tasks:
            done = finished_shard(task)
            if done is None:
                todo.append(task)
            else:
                record(done)
        report.up_to_date = not todo and (plan.version_root / mf.MANIFEST).is_file()
        for result in runner(todo, workers, plan.worker):
            record(result)
        if report.scenes == 0:
            raise CacheError(
                f"no scene could be built ({len(report.quarantined)} files quarantined)",
                path=plan.version_root,
            )
        base = plan.manifest_base
        index = intact_index(plan.version_root) if report.up_to_date else None
        if index is None:
            index = build_index(plan.version_root, Path(raw).resolve(), base["format"],
                                plan.tasks, report.results, base, workers,
                                source_hashes=plan.source_hashes)  # fmt: skip
        mf.write_manifest(plan.version_root, {**base, "index": index}, report.results)
        # A finished version keeps no lock file (removed while still held: a build that opened
        # it meanwhile is refused as usual, and one after finds the version up to date).
        (plan.version_root / LOCK_FILE).unlink(missing_ok=True)
    report.seconds = time.perf_counter() - t0
    return report


def previous_versions(plan: BuildPlan, *, refuse_new_version: bool) -> list[str]:
    """Why the newest other version under the plan's root differs from the plan (empty when
    there is none); with ``refuse_new_version``, a :class:`VersionMismatchError` instead."""
    root = LocalStore(plan.version_root.parent)
    others = [v for v in mf.list_versions(root)  # views (named by the user, not v-<id>) aside
              if v.location != plan.version_root and v.name.startswith("v-")]  # fmt: skip
    if not others:
        return []
    latest = mf.find_version(root) if root.is_file(mf.LATEST) else others[-1]
    try:
        previous = mf.explain_difference(mf.read_manifest(latest), plan.manifest_base)
    except CacheError as exc:
        previous = [f"previous version unreadable: {exc}"]
    if refuse_new_version and latest.location != plan.version_root:
        raise VersionMismatchError(
            f"existing version {latest.name} differs ({'; '.join(previous)}); not building a "
            "new version",
            path=root.where(),
        )
    return previous


def remove_leftovers(plan: BuildPlan) -> None:
    """Remove what killed builds of this version left: temporary shard folders and the temporary
    files of a manifest write (only the holder of the version's lock may)."""
    for split_dir in sorted({plan.version_root / t.split for t in plan.tasks}):
        if split_dir.is_dir():
            for stale in split_dir.glob(".shard-*.incomplete-*"):
                shutil.rmtree(stale, ignore_errors=True)
    for path in mf.stale_temporaries(plan.version_root):
        path.unlink(missing_ok=True)
