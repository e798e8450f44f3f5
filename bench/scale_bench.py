"""Scaling benchmarks: build-cache on 1 → 2 local workers, the Ray engine against the local one on
the same machine, and DDP training steps/s on 1 → 2 CPU processes.

Every measurement runs in a fresh child process (a Ray instance or a process group never outlives
its measurement). Rows are ``(measurement, value, note)`` like :mod:`bench.pipeline_bench`.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

Row = tuple[str, str, str]
"""(measurement, value, note)."""

RAY_OVERHEAD_TARGET = 0.20
"""Ray's wall time may exceed the local engine's by at most this fraction (same machine)."""

_BUILD = """
import json, sys, time
from pathlib import Path
from ftgn.pipeline.cache.builder.driver import build_cache
from ftgn.pipeline.cache.builder.engines import run_local
from ftgn.pipeline.config import CacheConfig

raw, out, engine = Path(sys.argv[1]), Path(sys.argv[2]), sys.argv[4]
workers, spm = int(sys.argv[3]), int(sys.argv[5])
t0 = time.perf_counter()
runner, startup = run_local, 0.0
if engine == "ray":
    import ray
    from ftgn.pipeline.cache.builder.engines import run_ray
    ray.init(address="local", num_cpus=workers, include_dashboard=False, log_to_driver=False)
    startup, runner = time.perf_counter() - t0, run_ray
t1 = time.perf_counter()
r = build_cache(raw, raw / "map_files", out, splits=["train"], workers=workers,
                config=CacheConfig(scenes_per_shard=spm), runner=runner)
build = time.perf_counter() - t1
print(json.dumps({"startup": startup, "build": build, "scenes": r.scenes}))
"""


def _build(raw: Path, out: Path, workers: int, engine: str, spm: int) -> dict:
    """One build-cache in a child process: {startup, build, scenes} (seconds, count)."""
    shutil.rmtree(out, ignore_errors=True)
    cmd = [sys.executable, "-c", _BUILD, str(raw), str(out), str(workers), engine, str(spm)]
    res = subprocess.run(cmd, capture_output=True, text=True, check=True)
    shutil.rmtree(out, ignore_errors=True)
    return json.loads(res.stdout.strip().splitlines()[-1])


def bench_ray_vs_local(raw: Path, work: Path, workers: int = 2, spm: int = 256) -> list[Row]:
    """The same build on ``workers`` local processes and on ``workers`` Ray actors."""
    try:
        import ray  # noqa: F401
    except ImportError:
        return [("build-cache, Ray engine", "skipped", "Ray not installed: pip install '.[ray]'")]
    local = _build(raw, work / "scale-local", workers, "local", spm)
    on_ray = _build(raw, work / "scale-ray", workers, "ray", spm)
    steady = on_ray["build"] / local["build"] - 1
    total = (on_ray["startup"] + on_ray["build"]) / local["build"] - 1
    verdict = "within" if total <= RAY_OVERHEAD_TARGET else "over"
    return [
        (f"build-cache, local engine, {workers} workers", f"{local['build']:.1f} s",
         f"{local['scenes']} scenes"),
        (f"build-cache, Ray engine, {workers} actors", f"{on_ray['build']:.1f} s",
         f"+ {on_ray['startup']:.1f} s to start a local Ray instance"),
        ("Ray overhead, running cluster", f"{steady:+.0%}",
         "actors start, maps load, results return"),
        ("Ray overhead, incl. starting Ray", f"{total:+.0%}",
         f"target ≤ {RAY_OVERHEAD_TARGET:.0%}: {verdict}; fixed cost, shrinks with data size"),
    ]  # fmt: skip


_TRAIN = """
import json, os, sys, time
from pathlib import Path
from ftgn.modeling.model import ModelConfig
from ftgn.modeling.train import TrainConfig, train

cache, run = Path(sys.argv[1]), Path(sys.argv[2])
steps, batch, threads, hidden = map(int, sys.argv[3:7])
marks = []
train(cache_root=cache, split="val", val_split=None, run_dir=run,
      model_config=ModelConfig(hidden=hidden),
      train_config=TrainConfig(epochs=100, batch_size=batch, num_workers=0, threads=threads,
                               max_steps=steps, log_every=10**6),
      on_step_hook=lambda model, step: marks.append(time.perf_counter()))
if os.environ.get("RANK", "0") == "0":
    print(json.dumps({"marks": marks}))
"""


def _steps_per_s(cache: Path, work: Path, nproc: int, threads: int, steps: int, batch: int,
                 hidden: int, warmup: int = 3) -> float:  # fmt: skip
    """Training steps/s after ``warmup`` steps, of ``nproc`` torchrun ranks of ``threads`` each."""
    run = work / f"scale-ddp-{nproc}x{threads}"
    shutil.rmtree(run, ignore_errors=True)
    args = [str(cache), str(run), str(steps), str(batch), str(threads), str(hidden)]
    if nproc == 1:
        cmd = [sys.executable, "-c", _TRAIN, *args]
    else:
        script = work / "scale_train.py"
        script.write_text(_TRAIN)
        cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone",
               f"--nproc-per-node={nproc}", str(script), *args]  # fmt: skip
    env = {**os.environ, "OMP_NUM_THREADS": str(threads)}
    res = subprocess.run(cmd, capture_output=True, text=True, check=True, env=env)
    marks = json.loads(res.stdout.strip().splitlines()[-1])["marks"]
    shutil.rmtree(run, ignore_errors=True)
    return (len(marks) - 1 - warmup) / (marks[-1] - marks[warmup])


def bench_ddp(
    raw: Path, work: Path, steps: int = 23, batch: int = 32, hidden: int = 64
) -> list[Row]:
    """Steps/s of one global batch of ``batch`` scenes on 1 process and on 2 DDP ranks (gloo)."""
    from ftgn.pipeline.cache.builder.driver import build_cache
    from ftgn.pipeline.config import CacheConfig

    cache = work / "scale-ddp-cache"
    build_cache(raw, raw / "map_files", cache, splits=["val"], workers=2,
                config=CacheConfig(scenes_per_shard=256))  # fmt: skip
    one = _steps_per_s(cache, work, 1, 1, steps, batch, hidden)
    two = _steps_per_s(cache, work, 2, 1, steps, batch, hidden)
    note = f"global batch {batch}, H={hidden}, 1 thread per process, {os.cpu_count()} CPUs"
    return [
        ("DDP steps/s, 1 process", f"{one:.2f}", note),
        ("DDP steps/s, 2 processes (gloo)", f"{two:.2f}", f"{batch // 2} scenes per rank and step"),
        ("DDP scaling 1 → 2 processes", f"{two / one:.2f}×", "ideal 2×: same global batch"),
    ]
