"""Pipeline benchmarks: parse, scene building, build-cache scaling, bytes per scene, worker RSS."""

from __future__ import annotations

import io
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import polars as pl

from ftgn.pipeline.av1.csv import POLARS_SCHEMA
from ftgn.pipeline.av1.sequence import read_sequence
from ftgn.pipeline.config import SceneConfig
from ftgn.pipeline.format_registry import get_format
from ftgn.pipeline.parsed_maps import CACHE_ENV
from ftgn.pipeline.scene import build_scene

Row = tuple[str, str, str]
"""(measurement, value, note)."""


def ensure_data(root: Path, scenes: int, seed: int = 0, profile: str = "demo") -> Path:
    """Synthetic raw data of a synth profile under ``root/raw-[<profile>-]<scenes>`` (generated
    once, then reused; the demo profile keeps its old folder name)."""
    raw = root / (f"raw-{scenes}" if profile == "demo" else f"raw-{profile}-{scenes}")
    if not (raw / "map_files").is_dir():
        from ftgn.pipeline.av1.synth import SynthConfig, write_dataset

        tmp = root / f".{raw.name}.tmp"
        shutil.rmtree(tmp, ignore_errors=True)
        t0 = time.perf_counter()
        write_dataset(tmp, SynthConfig.of_profile(profile, scenes=scenes, seed=seed))
        print(f"  synthesized {scenes} {profile} scenes in {time.perf_counter() - t0:.1f} s",
              flush=True)  # fmt: skip
        tmp.rename(raw)
    return raw


def train_files(raw: Path, limit: int | None = None) -> list[Path]:
    files = sorted((raw / "train" / "data").glob("*.csv"))
    return files[:limit] if limit else files


def bench_parse_and_build(raw: Path, n: int) -> list[Row]:
    """Single-core rates: bare polars parse, validated read, and the full scene chain."""
    files = train_files(raw, n)
    blobs = [f.read_bytes() for f in files]
    t0 = time.perf_counter()
    for b in blobs:
        pl.read_csv(io.BytesIO(b), schema=POLARS_SCHEMA)
    parse = len(blobs) / (time.perf_counter() - t0)
    cfg = SceneConfig()
    av1 = get_format("av1")
    map_s = {}
    for label, cache in (("parse", "off"), ("cached", os.environ.get(CACHE_ENV, "off"))):
        os.environ[CACHE_ENV], previous = cache, os.environ.get(CACHE_ENV)
        for _ in range(2 if label == "cached" else 1):  # the first cached load may write it
            maps = av1.open_maps(av1.map_files(raw / "map_files"))
            t0 = time.perf_counter()
            for city in maps:
                maps[city]
            map_s[label] = time.perf_counter() - t0
        if previous is None:
            del os.environ[CACHE_ENV]
        else:
            os.environ[CACHE_ENV] = previous
    lanes_per_city = "/".join(f"{len(maps[c].table):,}" for c in maps)
    t0 = time.perf_counter()
    raws = [read_sequence(f, "train", cfg) for f in files]
    read = len(files) / (time.perf_counter() - t0)
    t0 = time.perf_counter()
    scenes = [build_scene(r, maps[r.city], "train", cfg) for r in raws]
    stages = len(files) / (time.perf_counter() - t0)
    end_to_end = 1.0 / (1.0 / read + 1.0 / stages)
    lanes = sorted(s.num_lanes for s in scenes)[len(scenes) // 2]
    agents = sorted(s.num_agents for s in scenes)[len(scenes) // 2]
    nodes = [s.num_lanes + s.num_agents for s in scenes]
    return [
        ("bare polars parse (1 core)", f"{parse:,.0f} files/s", f"{len(files)} train CSVs from memory"),
        ("read + validate (1 core)", f"{read:,.0f} scenes/s", "read_sequence from disk"),
        ("normalize/lanes/edges (1 core)", f"{stages:,.0f} scenes/s", f"median {agents} agents, {lanes} lanes; {sorted(nodes)[len(nodes) // 2]} (max {max(nodes)}) nodes a scene"),
        ("scene building, CSV → record (1 core)", f"{end_to_end:,.0f} scenes/s", f"{parse / end_to_end:.1f}× the bare parse; target ≥ 300 and within 3× the bare parse (dense); official FTGN ~10"),
        ("map parse + index, both cities", f"{map_s['parse']:.2f} s", f"{lanes_per_city} lane segments; XML parsed (no map cache)"),
        ("map load + index from the map cache", f"{map_s['cached']:.2f} s", f"{CACHE_ENV}={os.environ.get(CACHE_ENV)}"),
    ]  # fmt: skip


def _build(raw: Path, out: Path, workers: int, variants: int, spm: int) -> dict:
    """Run build-cache in a child process; its wall time and the peak RSS of it and its workers."""
    shutil.rmtree(out, ignore_errors=True)
    code = (
        "import json, resource, sys, time\n"
        "from pathlib import Path\n"
        "from ftgn.pipeline.cache.builder.driver import build_cache\n"
        "from ftgn.pipeline.config import AugmentConfig, CacheConfig\n"
        "raw, out, w, k, m = Path(sys.argv[1]), Path(sys.argv[2]), *map(int, sys.argv[3:6])\n"
        "t0 = time.perf_counter()\n"
        "r = build_cache(raw, raw / 'map_files', out, splits=['train'], workers=w,\n"
        "                config=CacheConfig(scenes_per_shard=m, augment=AugmentConfig(variants=k)))\n"
        "dt = time.perf_counter() - t0\n"
        "print(json.dumps({'seconds': dt, 'scenes': r.scenes,\n"
        "  'bytes': sum(x.bytes for x in r.results),\n"
        "  'self_rss_mb': resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,\n"
        "  'child_rss_mb': resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024}))\n"
    )
    cmd = [sys.executable, "-c", code, str(raw), str(out), str(workers), str(variants), str(spm)]
    res = subprocess.run(cmd, capture_output=True, text=True, check=True)
    return json.loads(res.stdout.strip().splitlines()[-1])


def bench_cli_build(raw: Path, work: Path, scenes: int = 1000) -> list[Row]:
    """``ftgn-prep build-cache`` as a user runs it on the first ``scenes`` train files: wall time
    including the interpreter's start-up and imports, next to the rate the tool prints (its own
    count, from planning to the manifest). Best of two runs each, the first of which caches
    the bytecode."""
    src = work / f"cli-{raw.name}-{scenes}"
    if not (src / "train" / "data").is_dir():
        (src / "train" / "data").mkdir(parents=True)
        for f in train_files(raw, scenes):
            shutil.copy(f, src / "train" / "data" / f.name)
    exe = Path(sys.executable).with_name("ftgn-prep")
    # As a user's second run: bytecode cached. An environment that sets PYTHONDONTWRITEBYTECODE
    # (this project's machine does) would otherwise compile ftgn's ~60 modules in every run.
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    env["PYTHONPYCACHEPREFIX"] = str(work / "pycache")
    rows: list[Row] = []
    for workers in (0, 1):
        best: tuple[float, float] | None = None
        for _ in range(2):
            out = work / "cli-cache"
            shutil.rmtree(out, ignore_errors=True)
            t0 = time.perf_counter()
            res = subprocess.run([str(exe), "build-cache", str(src), "--maps", str(raw / "map_files"),
                                  "--cache", str(out), "--split", "train", "--workers", str(workers)],
                                 capture_output=True, text=True, check=True, env=env)  # fmt: skip
            wall = time.perf_counter() - t0
            own = float(res.stdout.rsplit("scenes in ", 1)[1].split(" s", 1)[0])
            best = (wall, own) if best is None or wall < best[0] else best
        assert best is not None
        wall, own = best
        n = len(train_files(src))
        rows.append((f"ftgn-prep build-cache --workers {workers}, {n:,} scenes, wall",
                     f"{n / wall:,.0f} scenes/s",
                     f"{wall:.1f} s incl. start-up (bytecode cached); the tool's own count {own:.1f} s ({n / own:,.0f} scenes/s); "
                     "target (dense) ≥ 300 scenes/s incl. start-up"))  # fmt: skip
    shutil.rmtree(work / "cli-cache", ignore_errors=True)
    return rows


def bench_build_cache(raw: Path, small_raw: Path, work: Path, spm: int = 512) -> list[Row]:
    rows: list[Row] = []
    t0 = time.perf_counter()
    for p in [*train_files(raw), *(raw / "map_files").iterdir()]:
        p.read_bytes()
    warm = time.perf_counter() - t0
    files = train_files(raw)
    blobs_t0 = time.perf_counter()
    for f in files:
        pl.read_csv(f, schema=POLARS_SCHEMA)
    bare = time.perf_counter() - blobs_t0
    rows.append(
        (
            "bare polars parse of the same files",
            f"{bare:.1f} s",
            f"{len(files)} files (page cache warm, {warm:.1f} s read)",
        )
    )
    results = {}
    for workers in (1, 2):
        r = _build(raw, work / f"cache-w{workers}", workers, 0, spm)
        results[workers] = r
        rate = r["scenes"] / r["seconds"]
        rss = r["self_rss_mb"] if workers == 1 else r["child_rss_mb"]
        rows.append((f"build-cache, {workers} worker(s)", f"{rate:,.0f} scenes/s",
                     f"{r['seconds']:.1f} s for {r['scenes']} scenes ({r['seconds'] / bare:.1f}× bare parse); "
                     f"peak RSS per worker {rss:.0f} MB"))  # fmt: skip
    rows += bench_cli_build(raw, work)
    rows.append(("build-cache scaling 1 → 2 workers",
                 f"{results[1]['seconds'] / results[2]['seconds']:.2f}×", "2 cores"))  # fmt: skip
    r0 = results[1]
    rows.append(
        (
            "bytes per scene, no variants",
            f"{r0['bytes'] / r0['scenes']:,.0f} B",
            "target ≤ 15 KB; official ~51 KB",
        )
    )
    r4 = _build(raw, work / "cache-k4", 2, 4, spm)
    rows.append(
        (
            "bytes per scene, 4 augmentation variants",
            f"{r4['bytes'] / r4['scenes']:,.0f} B",
            "parameters, not copies",
        )
    )
    small = _build(small_raw, work / "cache-small", 2, 0, spm)
    rows.append(("peak worker RSS, 10× smaller dataset", f"{small['child_rss_mb']:.0f} MB",
                 f"vs {results[2]['child_rss_mb']:.0f} MB at full size: bounded by the shard"))  # fmt: skip
    for d in work.glob("cache-*"):
        shutil.rmtree(d, ignore_errors=True)
    return rows
