"""Demo vs dense profile in one process (the same load for both): bare parse, CSV → scene rate,
nodes a scene, map load; then one dense city map parsed from XML vs read from the map cache.

Usage: ``python -m bench.profiles_bench DEMO_RAW DENSE_RAW [MAP_CACHE]`` (raw folders of
``ftgn-prep synth --profile demo`` and ``--profile dense``).
"""

import io
import os
import sys
import time
from pathlib import Path

import polars as pl

from ftgn.pipeline import parsed_maps as map_cache
from ftgn.pipeline.av1.csv import POLARS_SCHEMA
from ftgn.pipeline.av1.sequence import read_sequence
from ftgn.pipeline.av1.vector_map import read_vector_map
from ftgn.pipeline.config import SceneConfig
from ftgn.pipeline.format_registry import get_format
from ftgn.pipeline.scene import build_scene


def load():
    return " ".join(open("/proc/loadavg").read().split()[:3])


cfg = SceneConfig()
av1 = get_format("av1")
CACHE = sys.argv[3] if len(sys.argv) > 3 else ".bench/map-cache"
for prof, raw in (("demo", Path(sys.argv[1])), ("dense", Path(sys.argv[2]))):
    files = sorted((raw / "train" / "data").glob("*.csv"))[:100]
    blobs = [f.read_bytes() for f in files]
    t0 = time.perf_counter()
    for b in blobs:
        pl.read_csv(io.BytesIO(b), schema=POLARS_SCHEMA)
    bare = len(blobs) / (time.perf_counter() - t0)
    os.environ["FTGN_MAP_CACHE"] = CACHE
    maps = av1.open_maps(av1.map_files(raw / "map_files"))
    t0 = time.perf_counter()
    for c in maps:
        maps[c]
    first = time.perf_counter() - t0
    maps = av1.open_maps(av1.map_files(raw / "map_files"))
    t0 = time.perf_counter()
    for c in maps:
        maps[c]
    cached = time.perf_counter() - t0
    t0 = time.perf_counter()
    scenes = []
    for f in files:
        r = read_sequence(f, "train", cfg)
        scenes.append(build_scene(r, maps[r.city], "train", cfg))
    rate = len(files) / (time.perf_counter() - t0)
    nodes = sorted(s.num_agents + s.num_lanes for s in scenes)
    print(
        f"{prof}: bare polars {bare:.0f} files/s; CSV->scene {rate:.0f} scenes/s ({bare / rate:.1f}x bare); "
        f"nodes median {nodes[len(nodes) // 2]} max {nodes[-1]}; maps first load {first:.2f} s, cached {cached:.2f} s; load {load()}",
        flush=True,
    )
# one dense city cold vs cached
p = next((Path(sys.argv[2]) / "map_files").glob("*MIA*"))
t0 = time.perf_counter()
t = read_vector_map(p, "MIA")
cold = time.perf_counter() - t0
t0 = time.perf_counter()
t2 = map_cache.cached_table(p, "MIA", read_vector_map)
warm = time.perf_counter() - t0
print(
    f"dense MIA map ({len(t):,} lanes): XML parse {cold:.2f} s, cache read {warm:.3f} s ({cold / warm:.0f}x); load {load()}",
    flush=True,
)
