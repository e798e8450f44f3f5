"""``build-cache``: raw Argoverse files → shards of one dataset version, in parallel, resumably.

Each shard is a fixed slice of a split's sorted input files, built whole by one worker process:
the shard's content depends only on its files and the config, so any worker count gives the same
bytes. A shard is written under a temporary name, checksummed, given its sidecar and renamed; a
rerun keeps every finished shard whose checksums still verify and builds the rest. The manifest is
written last. Bad input files are quarantined with their reason; the build goes on.
"""

from __future__ import annotations

import fcntl
import json
import os
import shutil
import time
from collections import Counter
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, ThreadPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from multiprocessing import get_context
from pathlib import Path
from typing import Any

import numpy as np

from ftgn.errors import (
    CacheError,
    InputError,
    LockedError,
    VersionMismatchError,
)
from ftgn.pipeline.augment import derive_params
from ftgn.pipeline.cache import manifest as mf
from ftgn.pipeline.cache.shard import (
    SCHEMA_VERSION,
    SHARD_INFO,
    array_checksums,
    combined_checksum,
    scene_columns,
    write_shard,
)
from ftgn.pipeline.config import CacheConfig, to_dict
from ftgn.pipeline.formats import AV1_SPLIT_DIRS, get_format
from ftgn.pipeline.maps import MapStore
from ftgn.pipeline.records import SceneRecord

SPLIT_DIRS = AV1_SPLIT_DIRS
"""Split name → folder name of the Argoverse 1 release (kept for callers; see formats.py)."""


@dataclass(frozen=True, kw_only=True)
class ShardTask:
    split: str
    index: int
    files: tuple[str, ...]
    """Absolute input paths, in shard order."""
    rel_files: tuple[str, ...]
    """The same paths relative to the raw root (as recorded in sidecars)."""
    version_root: str
    version_id: str
    config: CacheConfig

    @property
    def name(self) -> str:
        return f"shard-{self.index:05d}.zarr"

    @property
    def rel_path(self) -> str:
        return f"{self.split}/{self.name}"


@dataclass(frozen=True, kw_only=True)
class ShardResult:
    split: str
    index: int
    path: str
    scene_ids: tuple[str, ...]
    cities: dict[str, int]
    checksums: dict[str, str]
    checksum: str
    quarantine: tuple[dict[str, str], ...]
    bytes: int
    seconds: float
    reused: bool = False

    @property
    def num_scenes(self) -> int:
        return len(self.scene_ids)


@dataclass(kw_only=True)
class BuildReport:
    version_root: Path
    version_id: str
    results: list[ShardResult] = field(default_factory=list)
    previous: list[str] = field(default_factory=list)
    """Why an older version under the same root was not reused."""
    up_to_date: bool = False
    seconds: float = 0.0

    @property
    def scenes(self) -> int:
        return sum(r.num_scenes for r in self.results)

    @property
    def quarantined(self) -> list[dict[str, str]]:
        return [q for r in self.results for q in r.quarantine]


# --------------------------------------------------------------------------- discovery


def discover_inputs(
    raw: Path, splits: Sequence[str] | None, input_format: str = "av1"
) -> dict[str, list[Path]]:
    """Split → sorted input paths in the format's release layout (``formats.py``)."""
    return get_format(input_format).discover(raw, splits)


# --------------------------------------------------------------------------- worker side

_MAPS: MapStore | None = None


def _init_worker(map_files: dict[str, str], max_points: int) -> None:
    global _MAPS
    # Only av1 has shared city maps (av2's map_files is empty); r16: the cache split passes the
    # format here and calls get_format(config.format).open_maps(map_files, max_points).
    _MAPS = get_format("av1").open_maps(map_files, max_points)


def scenes_for_files(
    task: ShardTask, maps: MapStore
) -> tuple[list[SceneRecord], list[dict[str, str]]]:
    """Scene records of a shard's good files and quarantine entries for the bad ones."""
    cfg = task.config.scene
    fmt = get_format(task.config.format)
    scenes: list[SceneRecord] = []
    bad: list[dict[str, str]] = []
    for path, rel in zip(task.files, task.rel_files, strict=True):
        try:
            scenes.append(fmt.read_scene(Path(path), task.split, cfg, maps))
        except InputError as exc:
            if exc.path is None:  # name the file, as `ftgn-prep inspect` does
                exc = type(exc)(exc.reason, path=path, row=exc.row, field=exc.field)
            reason = str(exc)
            bad.append({"split": task.split, "file": rel, "kind": exc.kind, "reason": reason})
    return scenes, bad


def build_shard(task: ShardTask) -> ShardResult:
    """Build one shard end to end (runs in a worker process); a failed write (a full disk)
    leaves no temporary folder and raises a :class:`CacheError`."""
    try:
        return _build_shard(task)
    except OSError as exc:
        split_dir = Path(task.version_root) / task.split
        shutil.rmtree(split_dir / f".{task.name}.incomplete-{os.getpid()}", ignore_errors=True)
        raise CacheError(
            f"cannot write the shard ({exc.strerror or exc}); free space, then rerun to resume",
            path=split_dir / task.name,
        ) from exc


def _build_shard(task: ShardTask) -> ShardResult:
    assert _MAPS is not None, "worker not initialized"
    t0 = time.perf_counter()
    scenes, bad = scenes_for_files(task, _MAPS)
    aug = task.config.augment
    scales, offsets = [], []
    for s in scenes:
        nvec = np.concatenate([np.diff(s.agent_offsets) - 1, np.diff(s.lane_offsets) - 1])
        sc, off = derive_params(task.version_id, s.scene_id, nvec, aug)
        scales.append(sc)
        offsets.append(off)
    k = aug.variants
    columns = scene_columns(
        scenes,
        np.stack(scales) if scales else np.zeros((0, k), np.float32),
        np.concatenate(offsets) if offsets else np.zeros((0, k, 2), np.float32),
        obs_steps=task.config.scene.obs_steps,
        future_steps=task.config.scene.for_split(task.split).future_steps,
    )
    split_dir = Path(task.version_root) / task.split
    split_dir.mkdir(parents=True, exist_ok=True)
    final = split_dir / task.name
    tmp = split_dir / f".{task.name}.incomplete-{os.getpid()}"
    if tmp.exists():
        shutil.rmtree(tmp)
    attrs = {
        "schema": "ftgn-shard",
        "schema_version": SCHEMA_VERSION,
        "version_id": task.version_id,
        "split": task.split,
        "index": task.index,
        "obs_steps": task.config.scene.obs_steps,
        "future_steps": task.config.scene.for_split(task.split).future_steps,
        "augment_variants": k,
    }
    write_shard(tmp, columns, attrs, task.config.compression_level)
    checksums = array_checksums(tmp)
    result = ShardResult(
        split=task.split,
        index=task.index,
        path=task.rel_path,
        scene_ids=tuple(s.scene_id for s in scenes),
        cities=dict(sorted(Counter(s.city for s in scenes).items())),
        checksums=checksums,
        checksum=combined_checksum(checksums),
        quarantine=tuple(bad),
        bytes=sum(f.stat().st_size for f in tmp.rglob("*") if f.is_file()),
        seconds=time.perf_counter() - t0,
    )
    sidecar = {"version_id": task.version_id, "files": list(task.rel_files), **_result_json(result)}
    mf.write_json_atomic(tmp / SHARD_INFO, sidecar)
    if final.exists():
        shutil.rmtree(final)
    os.rename(tmp, final)
    return result


def _result_json(r: ShardResult) -> dict[str, Any]:
    return {
        "split": r.split,
        "index": r.index,
        "path": r.path,
        "scene_ids": list(r.scene_ids),
        "cities": r.cities,
        "checksums": r.checksums,
        "checksum": r.checksum,
        "quarantine": list(r.quarantine),
        "bytes": r.bytes,
    }  # fmt: skip  (no timings: a sidecar is content, byte-identical across builds)


def finished_shard(task: ShardTask) -> ShardResult | None:
    """The result of an already complete, intact shard for exactly this task, else None."""
    final = Path(task.version_root) / task.rel_path
    info = final / SHARD_INFO
    if not info.is_file():
        return None
    try:
        side = json.loads(info.read_text())
    except (OSError, json.JSONDecodeError):
        return None
    if side.get("version_id") != task.version_id or side.get("files") != list(task.rel_files):
        return None
    if array_checksums(final) != side.get("checksums"):
        return None
    return ShardResult(
        split=side["split"], index=side["index"], path=side["path"],
        scene_ids=tuple(side["scene_ids"]), cities=side["cities"], checksums=side["checksums"],
        checksum=side["checksum"], quarantine=tuple(side["quarantine"]), bytes=side["bytes"],
        seconds=0.0, reused=True,
    )  # fmt: skip


# --------------------------------------------------------------------------- orchestration


class _Lock:
    """An exclusive ``flock`` on the version folder: a second build refuses clearly."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.fh: Any = None

    def __enter__(self) -> _Lock:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.fh = open(self.path, "a+")
        try:
            fcntl.flock(self.fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            self.fh.seek(0)
            holder = self.fh.read().strip() or "unknown"
            self.fh.close()
            raise LockedError(
                f"another build (pid {holder}) is writing this cache version; wait for it or "
                "stop it",
                path=self.path.parent,
            ) from None
        except OSError as exc:  # e.g. Lustre mounted noflock, some NFS setups
            self.fh.close()
            raise CacheError(
                f"cannot lock the cache version ({exc.strerror}); expected a filesystem with "
                "flock support (see 'Scaling out' in the README)",
                path=self.path.parent,
            ) from None
        self.fh.seek(0)
        self.fh.truncate()
        self.fh.write(str(os.getpid()))
        self.fh.flush()
        return self

    def __exit__(self, *exc: object) -> None:
        fcntl.flock(self.fh, fcntl.LOCK_UN)
        self.fh.close()


def _executor(workers: int, map_files: dict[str, str], max_points: int) -> ProcessPoolExecutor:
    # spawn: polars and zarr keep thread pools that do not survive fork.
    return ProcessPoolExecutor(
        max_workers=workers, mp_context=get_context("spawn"), initializer=_init_worker,
        initargs=(map_files, max_points),
    )  # fmt: skip


def run_local(
    tasks: Sequence[ShardTask], workers: int, map_files: dict[str, str], max_points: int
) -> Iterator[ShardResult]:
    """Run shard tasks on a local process pool; results in completion order."""
    if workers <= 1:
        _init_worker(map_files, max_points)
        for t in tasks:
            yield build_shard(t)
        return
    with _executor(workers, map_files, max_points) as pool:
        pending = {pool.submit(build_shard, t) for t in tasks}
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


def hash_inputs(paths: Sequence[Path], workers: int) -> list[str]:
    """Content hashes of the inputs; threads suffice, hashlib releases the GIL."""
    with ThreadPoolExecutor(max_workers=max(workers, 1)) as pool:
        return list(pool.map(mf.file_digest, paths, chunksize=64))


@dataclass(frozen=True, kw_only=True)
class BuildPlan:
    version_id: str
    version_root: Path
    manifest_base: dict[str, Any]
    tasks: tuple[ShardTask, ...]
    map_files: dict[str, str]


def plan_build(
    raw: Path, maps_dir: Path | None, out_root: Path, splits: Sequence[str] | None,
    config: CacheConfig, workers: int = 1,
) -> BuildPlan:  # fmt: skip
    """Discover and hash the inputs, derive the version id and cut the splits into shards.

    Every file of an input (AV1: the CSV; AV2: the parquet and its local map) is hashed; shared
    city maps (AV1, ``maps_dir``) are hashed once. ``maps_dir`` may be None for AV2.
    """
    raw, out_root = Path(raw).resolve(), Path(out_root)
    fmt = get_format(config.format)
    inputs = fmt.discover(raw, splits)
    map_paths = fmt.map_files(None if maps_dir is None else Path(maps_dir))
    parts = {p: fmt.input_files(p) for files in inputs.values() for p in files}
    all_files = [f for files in parts.values() for f in files]
    digests = hash_inputs(all_files, workers)
    file_hash = {p.relative_to(raw).as_posix(): d for p, d in zip(all_files, digests, strict=True)}
    map_hash = {city: mf.file_digest(p) for city, p in map_paths.items()}
    hashed = dict(file_hash)
    hashed.update({f"maps/{p.name}": map_hash[c] for c, p in map_paths.items()})
    code = mf.code_version()
    vid = mf.version_id(hashed, config, SCHEMA_VERSION, code)
    vroot = out_root / mf.version_dir_name(vid)
    tasks = []
    m = config.scenes_per_shard
    for split, files in inputs.items():
        rel = [p.relative_to(raw).as_posix() for p in files]
        for j, lo in enumerate(range(0, len(files), m)):
            tasks.append(
                ShardTask(
                    split=split, index=j, files=tuple(str(p) for p in files[lo : lo + m]),
                    rel_files=tuple(rel[lo : lo + m]), version_root=str(vroot), version_id=vid,
                    config=config,
                )
            )  # fmt: skip
    base = {
        "schema": mf.MANIFEST_SCHEMA["schema"],
        "schema_version": mf.MANIFEST_VERSION,
        "version_id": vid,
        "code_version": code,
        "shard_schema_version": SCHEMA_VERSION,
        "format": fmt.name,
        "config": to_dict(config),
        "inputs": {
            "maps": {c: {"file": p.name, "sha256": map_hash[c]} for c, p in map_paths.items()},
            "splits": {
                s: {
                    "files": len(f),
                    "digest": mf.inputs_digest(
                        {
                            r: file_hash[r]
                            for r in (x.relative_to(raw).as_posix() for p in f for x in parts[p])
                        }
                    ),
                }
                for s, f in inputs.items()
            },
        },
    }
    return BuildPlan(
        version_id=vid, version_root=vroot, manifest_base=base, tasks=tuple(tasks),
        map_files={c: str(p) for c, p in map_paths.items()},
    )  # fmt: skip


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
    runner: Callable[..., Iterator[ShardResult]] = run_local,
) -> BuildReport:
    """Build (or resume, or confirm) the dataset version that these inputs and config define."""
    t0 = time.perf_counter()
    out_root = Path(out_root)
    plan = plan_build(raw, maps_dir, out_root, splits, config, workers)
    previous: list[str] = []
    others = [v for v in mf.list_versions(out_root) if v != plan.version_root]
    if others:
        latest = mf.resolve_version(out_root) if (out_root / mf.LATEST).is_file() else others[-1]
        try:
            old = mf.read_manifest(latest)
            previous = mf.explain_difference(old, plan.manifest_base)
        except CacheError as exc:
            previous = [f"previous version unreadable: {exc}"]
        if refuse_new_version and latest != plan.version_root:
            raise VersionMismatchError(
                f"existing version {latest.name} differs ({'; '.join(previous)}); not building "
                "a new version",
                path=out_root,
            )
    report = BuildReport(
        version_root=plan.version_root, version_id=plan.version_id, previous=previous
    )
    if on_plan:
        on_plan(plan, previous)
    with _Lock(plan.version_root / ".lock"):
        for split_dir in {plan.version_root / t.split for t in plan.tasks}:
            if split_dir.is_dir():
                for stale in split_dir.glob(".shard-*.incomplete-*"):
                    shutil.rmtree(stale, ignore_errors=True)
        # Temporary files of a manifest write that was cut short (only this version writes them).
        for stale in [*plan.version_root.glob(".*.tmp*"), _latest_tmp(plan.version_root)]:
            stale.unlink(missing_ok=True)
        todo = []
        for task in plan.tasks:
            done = finished_shard(task)
            if done is None:
                todo.append(task)
            else:
                report.results.append(done)
                if on_shard:
                    on_shard(done)
        if not todo and (plan.version_root / mf.MANIFEST).is_file():
            report.up_to_date = True
        for result in runner(todo, workers, plan.map_files, config.scene.max_lane_points):
            report.results.append(result)
            if on_shard:
                on_shard(result)
        if report.scenes == 0:
            raise CacheError(
                f"no scene could be built ({len(report.quarantined)} files quarantined)",
                path=plan.version_root,
            )
        try:
            write_manifest(plan, report)
        except OSError as exc:
            raise CacheError(
                f"cannot write the manifest ({exc.strerror or exc}); free space, then rerun to "
                "finish",
                path=plan.version_root / mf.MANIFEST,
            ) from exc
    report.seconds = time.perf_counter() - t0
    return report


def write_manifest(plan: BuildPlan, report: BuildReport) -> None:
    results = sorted(report.results, key=lambda r: (r.split, r.index))
    splits: dict[str, Any] = {}
    for r in results:
        s = splits.setdefault(r.split, {"scenes": 0, "cities": Counter(), "shards": []})
        s["shards"].append(
            {"path": r.path, "first_scene": s["scenes"], "num_scenes": r.num_scenes,
             "checksum": r.checksum, "arrays": r.checksums, "bytes": r.bytes}
        )  # fmt: skip
        s["scenes"] += r.num_scenes
        s["cities"].update(r.cities)
    for s in splits.values():
        s["cities"] = dict(sorted(s["cities"].items()))
    quarantine = sorted(report.quarantined, key=lambda q: (q["split"], q["file"]))
    manifest = {**plan.manifest_base, "splits": splits, "quarantine": quarantine}
    qpath = plan.version_root / mf.QUARANTINE
    tmp = qpath.with_name(f".{qpath.name}.tmp")
    tmp.write_text("".join(json.dumps(q, sort_keys=True) + "\n" for q in quarantine))
    os.replace(tmp, qpath)
    mf.write_json_atomic(plan.version_root / mf.MANIFEST, manifest)
    latest = plan.version_root.parent / mf.LATEST
    tmp = _latest_tmp(plan.version_root)
    tmp.write_text(plan.version_root.name + "\n")
    os.replace(tmp, latest)


def _latest_tmp(version_root: Path) -> Path:
    """The temporary LATEST of one version: named by the version, so that only the holder of
    that version's lock writes (or removes) it."""
    return version_root.parent / f".{mf.LATEST}.tmp-{version_root.name}"
