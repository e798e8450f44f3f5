"""Engine conformance: every build-cache engine writes the same bytes, resumes and quarantines alike.

The Ray cases start Ray locally with 2 CPUs (once per module) and skip, saying why, when Ray is not
installed (``pip install '.[ray]'``).
"""

from __future__ import annotations

import dataclasses
import re
import shutil
import subprocess
import sys
from collections.abc import Callable, Generator, Iterator, Sequence
from pathlib import Path
from typing import Any, cast

import pytest
from helpers import cache_files
from typer.testing import CliRunner

from ftgn.cli.prep import app
from ftgn.errors import CacheError, ConfigError
from ftgn.pipeline.cache.builder import engines
from ftgn.pipeline.cache.builder.driver import BuildReport, build_cache
from ftgn.pipeline.cache.builder.engines import run_local
from ftgn.pipeline.cache.builder.planning import ShardTask, WorkerSpec, plan_build
from ftgn.pipeline.cache.builder.shard_worker import ShardResult, worker_for
from ftgn.pipeline.config import AugmentConfig, CacheConfig

pytestmark = pytest.mark.slow  # Ray and local engine builds: `make test`, not `make test-fast`

CFG = CacheConfig(scenes_per_shard=6, augment=AugmentConfig(variants=2))
BAD_FILE = "train/data/bad.csv"


@pytest.fixture(scope="module")
def raw(synth_raw: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The synthetic dataset plus one malformed file, so quarantine is part of the conformance."""
    out = tmp_path_factory.mktemp("engines") / "raw"
    shutil.copytree(synth_raw, out)
    (out / BAD_FILE).write_text("TIMESTAMP,TRACK_ID\n")
    return out


@pytest.fixture(scope="module")
def reference(raw: Path, tmp_path_factory: pytest.TempPathFactory) -> BuildReport:
    """The local engine with one worker: the bytes every engine must write."""
    root = tmp_path_factory.mktemp("reference")
    return build_cache(raw, raw / "map_files", root, workers=1, config=CFG)


@pytest.fixture(scope="module")
def ray_session() -> Iterator[str]:
    """A local Ray instance of 2 CPUs for this module; yields its address."""
    ray = pytest.importorskip("ray", reason="Ray is not installed (pip install '.[ray]')")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        yield ray.get_runtime_context().gcs_address
    finally:
        ray.shutdown()


@pytest.fixture(params=["local", "ray"])
def runner(request: pytest.FixtureRequest) -> Callable[..., Iterator[ShardResult]]:
    """Each engine's runner, as ``build_cache(..., runner=...)`` takes it."""
    if request.param == "ray":
        request.getfixturevalue("ray_session")
        return engines.run_ray
    return run_local


def test_same_bytes_version_and_quarantine(
    runner: Callable[..., Iterator[ShardResult]], raw: Path, reference: BuildReport, tmp_path: Path
) -> None:
    seen: list[ShardResult] = []
    report = build_cache(raw, raw / "map_files", tmp_path, workers=2, config=CFG, runner=runner,
                         on_shard=seen.append)  # fmt: skip
    assert report.version_id == reference.version_id
    assert cache_files(report.version_root) == cache_files(reference.version_root)
    assert [q["file"] for q in report.quarantined] == [BAD_FILE]
    plan = plan_build(raw, raw / "map_files", tmp_path, None, CFG)
    assert sorted((r.split, r.index) for r in seen) == sorted(
        (t.split, t.index) for t in plan.tasks
    )
    again = build_cache(raw, raw / "map_files", tmp_path, workers=2, config=CFG, runner=runner)
    assert again.up_to_date and all(r.reused for r in again.results)


def test_resume_after_an_interrupted_build(
    runner: Callable[..., Iterator[ShardResult]], raw: Path, reference: BuildReport, tmp_path: Path
) -> None:
    def interrupted(*args: Any, **kw: Any) -> Iterator[ShardResult]:
        # Both engines' runners are generators.
        results = cast(Generator[ShardResult, None, None], runner(*args, **kw))
        for _ in range(2):
            yield next(results)
        results.close()  # stops the engine with other shards in flight
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        build_cache(raw, raw / "map_files", tmp_path, workers=2, config=CFG, runner=interrupted)
    vroot = tmp_path / reference.version_root.name
    assert not (vroot / "manifest.json").exists()
    resumed = build_cache(raw, raw / "map_files", tmp_path, workers=2, config=CFG, runner=runner)
    assert sum(r.reused for r in resumed.results) >= 2
    assert cache_files(resumed.version_root) == cache_files(reference.version_root)
    assert not list(resumed.version_root.rglob("*.incomplete-*"))


def test_broken_map_quarantines_its_city_alike(
    runner: Callable[..., Iterator[ShardResult]], raw: Path, tmp_path: Path
) -> None:
    """A truncated map: that city's scenes are quarantined, the other city's build, on any engine
    (an actor parses the maps when it starts and must not die of a broken one)."""
    broken = tmp_path / "raw"
    shutil.copytree(raw, broken)
    (pit,) = (broken / "map_files").glob("*_PIT_*.xml")
    pit.write_bytes(pit.read_bytes()[:500])
    ref = build_cache(broken, broken / "map_files", tmp_path / "ref", workers=1, config=CFG)
    report = build_cache(broken, broken / "map_files", tmp_path / "c", workers=2, config=CFG,
                         runner=runner)  # fmt: skip
    kinds = {q["kind"] for q in report.quarantined if q["file"] != BAD_FILE}
    assert kinds == {"MapError"} and report.scenes > 0
    assert cache_files(report.version_root) == cache_files(ref.version_root)


def test_a_failed_shard_write_is_one_clear_error(
    runner: Callable[..., Iterator[ShardResult]], raw: Path, tmp_path: Path
) -> None:
    """An error inside a worker (here: the version folder cannot be created) reaches the caller as
    the same typed error on every engine, without the engine's own wrapping."""
    (tmp_path / "not-a-folder").write_text("")
    plan = plan_build(raw, raw / "map_files", tmp_path / "not-a-folder", ["val"], CFG)
    with pytest.raises(CacheError, match="cannot write the shard") as info:
        list(runner(plan.tasks, 2, plan.worker))
    assert type(info.value) is CacheError and "\n" not in str(info.value)


def test_a_worker_of_other_code_refuses_and_a_rerun_resumes(
    runner: Callable[..., Iterator[ShardResult]], raw: Path, reference: BuildReport, tmp_path: Path
) -> None:
    """ftgn edited while a build runs: the tasks after the second were planned by other code than
    the workers run. Each worker refuses them, on every engine; the build stops without a
    manifest, and a rerun keeps the shards built so far and builds the same bytes."""
    other = "0.0.0+planned-elsewhere"

    def edited_midway(
        tasks: Sequence[ShardTask], workers: int, spec: WorkerSpec
    ) -> Iterator[ShardResult]:
        tasks = [
            t if k < 2 else dataclasses.replace(t, code_version=other) for k, t in enumerate(tasks)
        ]
        yield from runner(tasks, workers, spec)

    with pytest.raises(
        CacheError,
        match=rf"runs ftgn code version \S+, the build was planned with {re.escape(other)}",
    ) as info:
        build_cache(raw, raw / "map_files", tmp_path, workers=2, config=CFG, runner=edited_midway)
    assert type(info.value) is CacheError and "\n" not in str(info.value)
    vroot = tmp_path / reference.version_root.name
    assert not (vroot / "manifest.json").exists()
    resumed = build_cache(raw, raw / "map_files", tmp_path, workers=2, config=CFG, runner=runner)
    assert sum(r.reused for r in resumed.results) >= 2
    assert cache_files(resumed.version_root) == cache_files(reference.version_root)


def test_a_task_of_other_code_is_refused_in_process(raw: Path, tmp_path: Path) -> None:
    plan = plan_build(raw, raw / "map_files", tmp_path, ["val"], CFG)
    task = dataclasses.replace(plan.tasks[0], code_version="0.0.0+other")
    with pytest.raises(CacheError, match=r"planned with 0\.0\.0\+other"):
        worker_for(plan.worker).build(task)
    with pytest.raises(CacheError, match="rerun to build the version of the current code"):
        list(run_local([task], 1, plan.worker))
    assert not list(tmp_path.rglob("shard-*"))


def test_more_actors_than_cpus_are_capped(ray_session: str, raw: Path, tmp_path: Path) -> None:
    plan = plan_build(raw, raw / "map_files", tmp_path, ["train"], CFG)
    results = list(engines.run_ray(plan.tasks, 2, plan.worker, actors=16))
    assert sorted(r.index for r in results) == [t.index for t in plan.tasks]


def test_other_code_version_on_a_node_is_refused() -> None:
    found = [("node-a", "0.1.0+aaa"), ("node-b", "0.1.0+bbb"), ("node-c", "0.1.0+aaa")]
    with pytest.raises(ConfigError, match=r"node\(s\) node-b run ftgn code version 0.1.0\+bbb"):
        engines.check_code_versions(found, "0.1.0+aaa")
    engines.check_code_versions(found[:1], "0.1.0+aaa")


def test_cli_ray_engine_on_a_running_cluster(
    ray_session: str, raw: Path, reference: BuildReport, tmp_path: Path
) -> None:
    """The installed entry point, in a fresh process, attaching to the module's cluster."""
    exe = Path(sys.executable).with_name("ftgn-prep")
    cmd = [str(exe), "build-cache", str(raw), "--maps", str(raw / "map_files"), "--cache", str(tmp_path),
           "--scenes-per-shard", "6", "--augment-variants", "2", "--engine", "ray",
           "--address", ray_session]  # fmt: skip
    res = subprocess.run(
        cmd, capture_output=True, text=True, timeout=600
    )  # a guard, not a speed target: slow under load
    assert res.returncode == 0, res.stdout + res.stderr
    assert "built" in res.stdout and "1 file(s) quarantined" in res.stdout
    built = tmp_path / reference.version_root.name
    assert cache_files(built) == cache_files(reference.version_root)


def test_missing_ray_fails_with_the_install_command(
    monkeypatch: pytest.MonkeyPatch, raw: Path, tmp_path: Path
) -> None:
    monkeypatch.setitem(sys.modules, "ray", None)  # makes `import ray` raise ImportError
    with pytest.raises(ConfigError, match=r"pip install 'ftgn\[ray\]'"):
        engines.get_runner("ray")
    res = CliRunner().invoke(app, ["build-cache", str(raw), "--maps", str(raw / "map_files"),
                                   "--cache", str(tmp_path), "--engine", "ray"])  # fmt: skip
    assert res.exit_code == 2 and "pip install 'ftgn[ray]'" in res.output
    assert not list(tmp_path.iterdir())  # refused before any work


@pytest.mark.parametrize(
    ("engine", "address", "match"),
    [("spark", None, "unknown engine 'spark'"), ("local", "auto", "--address is for --engine ray")],
    ids=["unknown-engine", "address-without-ray"],
)
def test_engine_options_are_checked(engine: str, address: str | None, match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        engines.get_runner(engine, address=address)


def test_a_script_without_a_main_guard_builds_on_several_workers(
    tiny_root: Path, tmp_path: Path
) -> None:
    """Spawned pool workers do not run the parent's ``__main__`` script again (multiprocessing
    would, before their first task: a script without an ``if __name__ == "__main__"`` guard
    then died as a broken pool), and the shards are the one-worker build's."""
    script = tmp_path / "build.py"
    script.write_text(
        "from pathlib import Path\n"
        "from ftgn.pipeline.cache.builder.driver import build_cache\n"
        "from ftgn.pipeline.config import CacheConfig\n"
        f"raw = Path({str(tiny_root)!r})\n"
        f"build_cache(raw, raw / 'map_files', Path({str(tmp_path / 'two')!r}), workers=2,\n"
        "            config=CacheConfig(scenes_per_shard=1))\n"
    )
    done = subprocess.run(
        [sys.executable, str(script)], capture_output=True, text=True, timeout=300
    )
    assert done.returncode == 0, done.stderr[-2000:]
    build_cache(tiny_root, tiny_root / "map_files", tmp_path / "one", workers=1,
                config=CacheConfig(scenes_per_shard=1))  # fmt: skip
    assert cache_files(tmp_path / "two") == cache_files(tmp_path / "one")
