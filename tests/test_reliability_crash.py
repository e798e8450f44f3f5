"""Crashes and interruptions: SIGKILL anywhere, two builds at once, a full disk, a dead worker.

Every test ends the same way: a rerun of the build leaves a cache root whose every file (but the
lock) is byte-identical to a clean build's, and ``verify`` finds nothing. In between, a shard
folder under its final name is always complete (intact sidecar and checksums): an interrupted
build never leaves a half shard that a reader would accept.

Kill points are exact: a child process patches one call (``os.rename`` of a shard, ``os.replace``
of the manifest, the shard writer's ``Path.write_bytes``, ...) to SIGKILL itself on its N-th
use, so no test hook lives in the production code. Random kill points come from a seeded delay
before SIGKILL of a ``ftgn-prep build-cache`` subprocess.
"""

from __future__ import annotations

import contextlib
import dataclasses
import errno
import json
import multiprocessing
import os
import random
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import pytest
from helpers import cache_files
from typer.testing import CliRunner

from ftgn.cli.prep import app
from ftgn.errors import CacheError, LockedError
from ftgn.pipeline.cache.builder.driver import build_cache
from ftgn.pipeline.cache.builder.planning import ShardTask, plan_build
from ftgn.pipeline.cache.builder.shard_worker import finished_shard
from ftgn.pipeline.cache.read.split_reader import open_cache
from ftgn.pipeline.cache.store import manifest as mf
from ftgn.pipeline.cache.store.shard_layout import ARRAYS
from ftgn.pipeline.cache.verify.check import verify_cache
from ftgn.pipeline.config import AugmentConfig, CacheConfig

pytestmark = pytest.mark.slow  # crash and SIGKILL tests: `make test`, not `make test-fast`

TINY = Path(__file__).parent / "data" / "av1_tiny"
SCENES_PER_SHARD = 3
CFG = CacheConfig(scenes_per_shard=SCENES_PER_SHARD, augment=AugmentConfig(variants=1))
TRAIN_FILES, TEST_FILES = 12, 3
SHARDS = -(-TRAIN_FILES // SCENES_PER_SHARD) + -(-TEST_FILES // SCENES_PER_SHARD)
ARRAYS_PER_SHARD = len(ARRAYS)

DRIVER = r"""
import json, os, signal, sys, time
from pathlib import Path

spec = json.loads(sys.argv[1])
from ftgn import atomic
from ftgn.pipeline.cache.builder import driver as build
from ftgn.pipeline.config import AugmentConfig, CacheConfig

OWNERS = {"os": os, "atomic": atomic, "Path": Path}
owner = OWNERS[spec["owner"]]
original = getattr(owner, spec["name"])
seen = [0]


def hit(args):
    return spec["match"] in " ".join(str(a) for a in args)


def wrapper(*args, **kwargs):
    if hit(args):
        seen[0] += 1
        if seen[0] == spec["nth"]:
            when = spec["when"]
            if when == "before":
                os.kill(os.getpid(), signal.SIGKILL)
            if when == "torn":  # write_json_atomic cut short: half the bytes in its temp file
                path = Path(args[0])
                data = json.dumps(args[1], indent=1, sort_keys=True).encode()
                final = spec.get("torn_final", False)
                target = path if final else path.with_name(f".{path.name}.tmp-{os.getpid()}")
                target.write_bytes(data[: len(data) // 2])
                os.kill(os.getpid(), signal.SIGKILL)
            if when == "pause":
                Path(spec["ready"]).touch()
                while not Path(spec["go"]).exists():
                    time.sleep(0.01)
            out = original(*args, **kwargs)
            if when == "after":
                os.kill(os.getpid(), signal.SIGKILL)
            return out
    return original(*args, **kwargs)


setattr(owner, spec["name"], wrapper)
config = CacheConfig(
    scenes_per_shard=spec["scenes_per_shard"], augment=AugmentConfig(variants=spec["variants"])
)
raw = Path(spec["raw"])
build.build_cache(raw, raw / "map_files", Path(spec["out"]), workers=1, config=config)
"""


@dataclasses.dataclass(frozen=True)
class KillPoint:
    id: str
    owner: str
    name: str
    match: str
    nth: int
    when: str
    torn_final: bool = False


KILL_POINTS = [
    # The shard writer's files: each array's zarr.json, then its chunk (the group's zarr.json first).
    KillPoint("first-array-of-first-shard", "Path", "write_bytes", "/zarr.json", 2, "before"),
    KillPoint("mid-shard-write", "Path", "write_bytes", "/c/", ARRAYS_PER_SHARD + 7, "after"),
    KillPoint("torn-sidecar", "atomic", "write_json_atomic", "shard.json", 2, "torn"),
    KillPoint("before-shard-rename", "os", "rename", ".incomplete-", 3, "before"),
    KillPoint("after-shard-rename", "os", "rename", ".incomplete-", 3, "after"),
    KillPoint("before-index-replace", "os", "replace", "index.parquet", 1, "before"),
    KillPoint("before-quarantine-replace", "os", "replace", "quarantine.jsonl", 1, "before"),
    KillPoint("torn-manifest-temp", "atomic", "write_json_atomic", "manifest.json", 1, "torn"),
    KillPoint("before-manifest-rename", "os", "replace", "manifest.json", 1, "before"),
    KillPoint("torn-manifest-in-place", "atomic", "write_json_atomic", "manifest.json", 1, "torn", True),
    KillPoint("after-manifest-before-latest", "os", "replace", "LATEST", 1, "before"),
]  # fmt: skip
"""``torn-manifest-in-place`` goes beyond a crash of this code (its writes are atomic): a file
system that loses the rename order; the rerun must still repair it."""


@pytest.fixture(scope="module")
def raw(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Tiny-map dataset: 12 train and 3 test sequences (copies of the fixtures, each shifted a
    little so that every scene differs), 5 shards of 3."""
    out = tmp_path_factory.mktemp("crash") / "raw"
    (out / "map_files").mkdir(parents=True)
    for f in (TINY / "map_files").iterdir():
        (out / "map_files" / f.name).write_bytes(f.read_bytes())
    sources = {"train": ["101.csv", "102.csv"], "test_obs": ["201.csv"]}
    for split, n in (("train", TRAIN_FILES), ("test_obs", TEST_FILES)):
        (out / split / "data").mkdir(parents=True)
        for k in range(n):
            lines = (TINY / split / "data" / sources[split][k % len(sources[split])]).read_text()
            rows = lines.splitlines()
            shifted = [rows[0]] + [_shift(r, 0.1 * k) for r in rows[1:]]
            (out / split / "data" / f"{1000 + k}.csv").write_text("\n".join(shifted) + "\n")
    return out


def _shift(row: str, dy_m: float) -> str:
    c = row.split(",")
    c[4] = f"{float(c[4]) + dy_m:.4f}"
    return ",".join(c)


@pytest.fixture(scope="module")
def clean(raw: Path, tmp_path_factory: pytest.TempPathFactory) -> dict[str, bytes]:
    root = tmp_path_factory.mktemp("clean") / "cache"
    report = build_cache(raw, raw / "map_files", root, workers=1, config=CFG)
    assert len(report.results) == SHARDS
    return cache_files(root)


def assert_no_half_shard(raw: Path, root: Path) -> None:
    """Every shard under its final name is complete: intact sidecar and checksums."""
    plan = plan_build(raw, raw / "map_files", root, None, CFG)
    by_path = {Path(t.version_root) / t.rel_path: t for t in plan.tasks}
    for shard in root.glob("v-*/*/shard-*.zarr"):
        task: ShardTask = by_path[shard]
        assert finished_shard(task) is not None, f"{shard} is under its final name but incomplete"


def resume_and_compare(raw: Path, root: Path, clean: dict[str, bytes]) -> None:
    build_cache(raw, raw / "map_files", root, workers=1, config=CFG)
    got = cache_files(root)
    assert sorted(got) == sorted(clean)
    assert got == clean
    assert verify_cache(root) == []


def run_driver(raw: Path, out: Path, point: KillPoint, **extra: object) -> subprocess.Popen[str]:
    spec = {**dataclasses.asdict(point), "raw": str(raw), "out": str(out),
            "scenes_per_shard": CFG.scenes_per_shard, "variants": CFG.augment.variants, **extra}  # fmt: skip
    return subprocess.Popen(
        [sys.executable, "-c", DRIVER, json.dumps(spec)],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )  # fmt: skip


@pytest.mark.parametrize("point", KILL_POINTS, ids=[p.id for p in KILL_POINTS])
def test_sigkill_at_exact_point_then_resume(
    point: KillPoint, raw: Path, clean: dict[str, bytes], tmp_path: Path
) -> None:
    root = tmp_path / "cache"
    proc = run_driver(raw, root, point)
    out, _ = proc.communicate(timeout=120)
    assert proc.returncode == -signal.SIGKILL, f"the kill point was never reached:\n{out}"
    assert_no_half_shard(raw, root)
    if not list(root.glob("v-*/" + mf.MANIFEST)) or point.torn_final:
        with pytest.raises(CacheError):
            open_cache(root, "train")
    resume_and_compare(raw, root, clean)


def test_killed_twice_then_resumed(raw: Path, clean: dict[str, bytes], tmp_path: Path) -> None:
    """A resume that is itself killed (after reusing 2 shards) still converges."""
    root = tmp_path / "cache"
    for nth in (2, 2):
        proc = run_driver(raw, root, KillPoint("x", "os", "rename", ".incomplete-", nth, "after"))
        proc.communicate(timeout=120)
        assert proc.returncode == -signal.SIGKILL
        assert_no_half_shard(raw, root)
    done = len(list(root.glob("v-*/*/shard-*.zarr")))
    assert done == 4
    resume_and_compare(raw, root, clean)


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_sigkill_at_random_time_then_resume(
    seed: int, raw: Path, clean: dict[str, bytes], tmp_path: Path
) -> None:
    """SIGKILL the whole ``build-cache`` process group (workers too) at a seeded random point:
    once a random number of shards is finished (0: once the build holds its lock), plus a random
    delay. Counting from the build's own progress keeps the points spread over the build however
    slowly a loaded machine starts Python; odd seeds run two worker processes."""
    rng = random.Random(seed)
    after_shards, delay_s, workers = rng.randint(0, SHARDS), rng.uniform(0.0, 0.2), 2 * (seed % 2)
    root = tmp_path / "cache"
    cmd = [sys.executable, "-c", "from ftgn.cli.prep import main; main()", "build-cache",
           str(raw), "--maps", str(raw / "map_files"), "--cache", str(root), "--workers",
           str(workers), "--scenes-per-shard", str(SCENES_PER_SHARD), "--augment-variants", "1"]  # fmt: skip
    proc = subprocess.Popen(
        cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True
    )
    deadline = time.monotonic() + 120
    while proc.poll() is None and time.monotonic() < deadline:
        started = bool(list(root.glob("v-*/.lock")))
        if started and len(list(root.glob("v-*/*/shard-*.zarr"))) >= after_shards:
            break
        time.sleep(0.002)
    time.sleep(delay_s)
    finished_first = proc.poll() is not None
    with contextlib.suppress(ProcessLookupError):  # a build that finished has no group left
        os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    shards = len(list(root.glob("v-*/*/shard-*.zarr")))
    manifest = bool(list(root.glob("v-*/" + mf.MANIFEST)))
    print(f"seed {seed} ({workers} workers): kill at >= {after_shards} shards + {delay_s:.3f} s "
          f"found {shards}/{SHARDS} shards, manifest {'written' if manifest else 'absent'}"
          f"{' (the build had finished)' if finished_first else ''}")  # fmt: skip
    assert_no_half_shard(raw, root)
    resume_and_compare(raw, root, clean)


# --------------------------------------------------------------------------- two builds at once


def test_second_build_refuses_while_first_holds_the_lock(
    raw: Path, clean: dict[str, bytes], tmp_path: Path
) -> None:
    root, ready, go = tmp_path / "cache", tmp_path / "ready", tmp_path / "go"
    pause = KillPoint("pause", "os", "rename", ".incomplete-", 2, "pause")
    first = run_driver(raw, root, pause, ready=str(ready), go=str(go))
    try:
        deadline = time.monotonic() + 60
        while not ready.exists():
            assert first.poll() is None and time.monotonic() < deadline, first.communicate()[0]
            time.sleep(0.01)
        before = cache_files(root)
        with pytest.raises(LockedError, match=rf"another build \(pid {first.pid}\)"):
            build_cache(raw, raw / "map_files", root, workers=1, config=CFG)
        r = CliRunner().invoke(
            app, ["build-cache", str(raw), "--maps", str(raw / "map_files"), "--cache", str(root),
                  "--workers", "0", "--scenes-per-shard", "3", "--augment-variants", "1"],
        )  # fmt: skip
        assert r.exit_code == 1 and f"another build (pid {first.pid})" in r.output, r.output
        assert cache_files(root) == before  # the refused builds wrote nothing
    finally:
        go.touch()
        out, _ = first.communicate(timeout=120)
    assert first.returncode == 0, out
    assert cache_files(root) == clean and verify_cache(root) == []


def test_two_builds_started_together(raw: Path, clean: dict[str, bytes], tmp_path: Path) -> None:
    """Racing builds: each either completes or refuses with the lock message; never a mix."""
    root = tmp_path / "cache"
    cmd = [sys.executable, "-c", "from ftgn.cli.prep import main; main()", "build-cache",
           str(raw), "--maps", str(raw / "map_files"), "--cache", str(root), "--workers", "0",
           "--scenes-per-shard", "3", "--augment-variants", "1"]  # fmt: skip
    procs = [subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
             for _ in range(2)]  # fmt: skip
    outs = [p.communicate(timeout=120)[0] for p in procs]
    codes = [p.returncode for p in procs]
    assert 0 in codes, outs
    for code, out in zip(codes, outs, strict=True):
        assert code == 0 or (code == 1 and "another build (pid" in out), out
    assert cache_files(root) == clean and verify_cache(root) == []


# --------------------------------------------------------------------------- a full disk


def enospc(*_: object) -> OSError:
    return OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))


def fail_nth(
    monkeypatch: pytest.MonkeyPatch, owner: object, name: str, nth: int,
    when: Callable[..., bool] | None = None,
) -> None:  # fmt: skip
    """Make the ``nth`` call of ``owner.name`` (among those ``when`` selects) fail with ENOSPC."""
    original = getattr(owner, name)
    count = [0]

    def wrapper(*args: object, **kwargs: object) -> object:
        if when is None or when(*args):
            count[0] += 1
            if count[0] == nth:
                raise enospc()
        return original(*args, **kwargs)

    monkeypatch.setattr(owner, name, wrapper)


def _chunk(path: Path, *_: object) -> bool:
    """A chunk file of a shard array (not metadata): the N-th lands in the second shard for
    N > #arrays."""
    return "/c/" in str(path)


def _fd_is(name: str) -> Callable[[int], bool]:
    """Selects fsync calls on the temporary file of ``name`` (via /proc/self/fd)."""
    return lambda fd: os.readlink(f"/proc/self/fd/{fd}").split("/")[-1].startswith(f".{name}.tmp")


@pytest.mark.skipif(not Path("/proc/self/fd").is_dir(), reason="needs /proc")
@pytest.mark.parametrize(
    ("blamed", "patch"),
    [
        ("train/shard-00001.zarr", lambda m: fail_nth(m, Path, "write_bytes", ARRAYS_PER_SHARD + 5, _chunk)),
        ("train/shard-00001.zarr", lambda m: fail_nth(m, os, "fsync", 2, _fd_is("shard.json"))),
        ("index.parquet", lambda m: fail_nth(m, os, "fsync", 1, _fd_is("index.parquet"))),
        ("manifest.json", lambda m: fail_nth(m, os, "fsync", 1, _fd_is("manifest.json"))),
    ],
    ids=["chunk-write", "sidecar", "index", "manifest"],
)  # fmt: skip
def test_full_disk_is_a_clean_error_and_resumable(
    blamed: str, patch: Callable[[pytest.MonkeyPatch], None], raw: Path,
    clean: dict[str, bytes], tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
) -> None:  # fmt: skip
    root = tmp_path / "cache"
    with monkeypatch.context() as m:
        patch(m)
        with pytest.raises(
            CacheError, match=r"\(No space left on device\); free space, then rerun"
        ) as info:
            build_cache(raw, raw / "map_files", root, workers=1, config=CFG)
    assert str(info.value).split(": ")[0].endswith(blamed)
    assert not list(root.rglob("*.incomplete-*")), "a failed shard write left its temp folder"
    assert_no_half_shard(raw, root)
    with pytest.raises(CacheError):
        open_cache(root, "train")
    resume_and_compare(raw, root, clean)


def test_full_disk_keeps_the_previous_version_readable(
    raw: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A new version that cannot be finished leaves LATEST on the old, intact one."""
    root = tmp_path / "cache"
    old = build_cache(raw, raw / "map_files", root, workers=1, config=CacheConfig())
    with monkeypatch.context() as m:
        fail_nth(m, os, "fsync", 1, _fd_is("manifest.json"))
        with pytest.raises(CacheError, match="cannot write the manifest"):
            build_cache(raw, raw / "map_files", root, workers=1, config=CFG)
    assert mf.resolve_version(root) == old.version_root
    assert len(open_cache(root, "train")) == TRAIN_FILES
    assert verify_cache(root) == []


# --------------------------------------------------------------------------- a dead worker


def test_killed_worker_is_a_clean_error_and_resumable(
    raw: Path, clean: dict[str, bytes], tmp_path: Path
) -> None:
    """A worker killed mid-build (the OOM killer) ends the build with a CacheError."""
    root = tmp_path / "cache"

    def kill_a_worker(_: object) -> None:
        for child in multiprocessing.active_children():
            if child.pid:
                os.kill(child.pid, signal.SIGKILL)
                break

    with pytest.raises(CacheError, match="a worker process died"):
        build_cache(raw, raw / "map_files", root, workers=2, config=CFG, on_shard=kill_a_worker)
    assert_no_half_shard(raw, root)
    resume_and_compare(raw, root, clean)
