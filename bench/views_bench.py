"""Views benchmarks: the scene index's cost in a build, making a view, and the loader over a sparse
view against the full version.

Usage: ``python -m bench.views_bench [--scenes N]`` (or ``python -m bench.run --only views``).
The cache is built afresh under ``.bench/cache-views`` (2 workers, shards of 512), so that the
index's share of a build is measured against a real build.
"""

from __future__ import annotations

import argparse
import shutil
import statistics
import time
from collections.abc import Callable
from pathlib import Path

from ftgn.modeling.data import ShardStream
from ftgn.pipeline.cache.builder.driver import build_cache
from ftgn.pipeline.cache.index.scene_index import dt_s, ensure_index, existing_shards, version_index
from ftgn.pipeline.cache.read.split_reader import open_cache
from ftgn.pipeline.cache.store import manifest as mf
from ftgn.pipeline.cache.summary.stats import cache_stats
from ftgn.pipeline.cache.views.make import ViewSpec, make_view
from ftgn.pipeline.config import CacheConfig

Row = tuple[str, str, str]


def _spread(values: list[float]) -> str:
    return f"{min(values):.2f}–{max(values):.2f}"


def _timed(fn: Callable[[], object], repeats: int) -> list[float]:
    out = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    return out


def _epoch_rate(where: Path) -> tuple[float, int, int]:
    """(scenes/s, scenes, shard decodes) of one shuffled epoch of ``where``'s train split, in
    this process (vectorize + detach; no collate, no augmentation)."""
    stream = ShardStream(open_cache(where, "train"), seed=0)
    t0 = time.perf_counter()
    n = sum(1 for _ in stream)
    return n / (time.perf_counter() - t0), n, stream.stats.decodes


def bench_views(raw: Path, work: Path, repeats: int = 3) -> list[Row]:
    root = work / "cache-views"
    shutil.rmtree(root, ignore_errors=True)
    t0 = time.perf_counter()
    report = build_cache(raw, raw / "map_files", root, workers=2,
                         config=CacheConfig(scenes_per_shard=512))  # fmt: skip
    build_s = time.perf_counter() - t0
    version = mf.find_version(root)
    manifest = mf.read_manifest(version)
    total = sum(i["scenes"] for i in manifest["splits"].values())
    rows: list[Row] = []
    # the index: decode only (what a build adds besides hashing), then with the inputs re-hashed
    decode = _timed(lambda: version_index(version, existing_shards(version, manifest),
                                          manifest["quarantine"], dt=dt_s(manifest)), repeats)  # fmt: skip
    hashed = _timed(lambda: ensure_index(root, raw=raw, workers=2), repeats)
    share = statistics.median(hashed) / build_s
    rows.append(("scene index of the version, from the shards", f"{statistics.median(decode):.2f} s",
                 f"{total:,} scenes, {len(existing_shards(version, manifest))} shards; range {_spread(decode)} s"))  # fmt: skip
    rows.append(("scene index with the inputs re-hashed (what a build adds)", f"{statistics.median(hashed):.2f} s",
                 f"range {_spread(hashed)} s; {100 * share:.0f}% of the build ({build_s:.1f} s, "
                 f"{report.scenes:,} scenes)"))  # fmt: skip
    stats = _timed(lambda: cache_stats(root), repeats)
    rows.append(("ftgn-prep stats, reading the index", f"{statistics.median(stats):.2f} s",
                 f"range {_spread(stats)} s; the shards' bytes are listed, not decoded"))  # fmt: skip
    index_kb = (Path(version.location) / "index.parquet").stat().st_size / 1e3
    rows.append(
        ("scene index file", f"{index_kb:,.0f} kB", f"{index_kb * 1e3 / total:.0f} B per scene")
    )
    # making views: each timed afresh (removed first), the bytes are those of the view's folder
    for label, name, spec in (
        ("view: 10% sample", "bench-sample10", ViewSpec(sample_fraction=0.1, sample_seed=0)),
        ("view: --where city = 'PIT'", "bench-pit", ViewSpec(where="city = 'PIT'")),
        ("view: --merge train,val", "bench-trainval", ViewSpec(merge=("train", "val"), merge_as="trainval")),
    ):  # fmt: skip

        def make(name: str = name, spec: ViewSpec = spec) -> None:
            shutil.rmtree(root / name, ignore_errors=True)
            make_view([root], name, spec)

        times = _timed(make, repeats)
        files = sorted(p.name for p in (root / name).iterdir())
        size = sum(p.stat().st_size for p in (root / name).iterdir())
        scenes = sum(i["scenes"] for i in mf.read_manifest(root / name)["splits"].values())
        assert files == ["index.parquet", "manifest.json"], files
        rows.append((f"{label} of {total:,} scenes", f"{statistics.median(times):.2f} s",
                     f"{scenes:,} scenes; {size:,} bytes written ({', '.join(files)}; no shard); "
                     f"range {_spread(times)} s"))  # fmt: skip
    make_view([root], "bench-first10", ViewSpec(splits=("train",),
              first=len(open_cache(root, "train")) // 10))  # fmt: skip
    make_view(
        [root], "bench-train10", ViewSpec(splits=("train",), sample_fraction=0.1, sample_seed=0)
    )
    # the loader: full version and the views interleaved, `repeats` rounds
    rates: dict[str, list[float]] = {"full": [], "sparse": [], "first": []}
    info: dict[str, tuple[int, int]] = {}
    for _ in range(repeats):
        for key, where in (("full", root), ("sparse", root / "bench-train10"),
                           ("first", root / "bench-first10")):  # fmt: skip
            rate, n, decodes = _epoch_rate(where)
            rates[key].append(rate)
            info[key] = (n, decodes)
    for key, label in (("full", "loader, full train split"),
                       ("sparse", "loader, 10% sample view of train"),
                       ("first", "loader, view of the first 10% of train")):  # fmt: skip
        n, decodes = info[key]
        rows.append((label, f"{statistics.median(rates[key]):,.0f} scenes/s",
                     f"{n:,} scenes, {decodes} shard decodes per epoch; range "
                     f"{min(rates[key]):,.0f}–{max(rates[key]):,.0f}"))  # fmt: skip
    return rows


def main() -> None:
    from bench import pipeline_bench
    from bench.run import show

    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--scenes", type=int, default=10_000)
    parser.add_argument("--work", type=Path, default=Path(".bench"))
    args = parser.parse_args()
    args.work.mkdir(exist_ok=True)
    raw = pipeline_bench.ensure_data(args.work, args.scenes)
    show("dataset versions and views", bench_views(raw, args.work))


if __name__ == "__main__":
    main()
