"""Argoverse 2 build-cache next to Argoverse 1: scenes/s and bytes/scene on generated data.

Both datasets come from ``ftgn-prep synth`` (``--format av2`` and the AV1 default) with the same
scene count; each train split is built ``repeats`` times in one child process per build, 1 worker,
one after the other in the same run, so the ratio is measured on the same machine state.
"""

from __future__ import annotations

import json
import shutil
import statistics
import subprocess
import sys
import time
from pathlib import Path

from bench.pipeline_bench import Row, ensure_data

_CODE = (
    "import json, sys, time\n"
    "from pathlib import Path\n"
    "from ftgn.pipeline.cache.builder.driver import build_cache\n"
    "from ftgn.pipeline.config import CacheConfig, av2_scene_config\n"
    "raw, out, fmt = Path(sys.argv[1]), Path(sys.argv[2]), sys.argv[3]\n"
    "cfg = CacheConfig(format='av2', scene=av2_scene_config()) if fmt == 'av2' else CacheConfig()\n"
    "maps = None if fmt == 'av2' else raw / 'map_files'\n"
    "t0 = time.perf_counter()\n"
    "r = build_cache(raw, maps, out, splits=['train'], workers=1, config=cfg)\n"
    "print(json.dumps({'seconds': time.perf_counter() - t0, 'scenes': r.scenes,\n"
    "                  'bytes': sum(x.bytes for x in r.results),\n"
    "                  'quarantined': len(r.quarantined)}))\n"
)


def ensure_av2_data(root: Path, scenes: int, seed: int = 0) -> Path:
    """Synthetic AV2 release under ``root/av2-raw-<scenes>`` (generated once, then reused)."""
    raw = root / f"av2-raw-{scenes}"
    if not (raw / "ftgn-synth.json").is_file():
        from ftgn.pipeline.av2.synth import Av2SynthConfig, write_av2_dataset

        shutil.rmtree(raw, ignore_errors=True)
        t0 = time.perf_counter()
        write_av2_dataset(raw, Av2SynthConfig(scenes=scenes, seed=seed))
        print(f"  synthesized {scenes} AV2 scenes in {time.perf_counter() - t0:.1f} s", flush=True)
    return raw


def _build(raw: Path, out: Path, fmt: str) -> dict[str, float]:
    shutil.rmtree(out, ignore_errors=True)
    cmd = [sys.executable, "-c", _CODE, str(raw), str(out), fmt]
    res = subprocess.run(cmd, capture_output=True, text=True, check=True)
    result: dict[str, float] = json.loads(res.stdout.strip().splitlines()[-1])
    return result


def bench_av2_build(work: Path, scenes: int, repeats: int = 3) -> list[Row]:
    """AV2 vs AV1 build-cache (train split, 1 worker): rate (median, range) and bytes/scene."""
    data = {"av2": ensure_av2_data(work, scenes), "av1": ensure_data(work, scenes, seed=0)}
    runs: dict[str, list[dict[str, float]]] = {"av1": [], "av2": []}
    for _ in range(repeats):
        for fmt in ("av1", "av2"):  # interleaved: both see the same machine load
            runs[fmt].append(_build(data[fmt], work / f"cache-{fmt}-bench", fmt))
    rows: list[Row] = []
    rates = {}
    for fmt in ("av1", "av2"):
        rs = [r["scenes"] / r["seconds"] for r in runs[fmt]]
        rates[fmt] = statistics.median(rs)
        last = runs[fmt][-1]
        rows.append((
            f"build-cache {fmt.upper()}, 1 worker ({int(last['scenes'])} train scenes)",
            f"{rates[fmt]:.1f} scenes/s ({min(rs):.1f}–{max(rs):.1f})",
            f"{last['bytes'] / last['scenes']:,.0f} B/scene, {int(last['quarantined'])} quarantined",
        ))  # fmt: skip
    rows.append(("AV2 / AV1 build rate", f"{rates['av2'] / rates['av1']:.2f}×",
                 f"median of {repeats} interleaved runs"))  # fmt: skip
    return rows
