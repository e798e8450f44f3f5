"""``make bench-kernels``: ``make demo``'s table under every kernel setting of this machine.

Each CPU kind sums float32 in its own order (torch's kernel set, MKL's and oneDNN's code paths,
NumPy's SIMD dispatch); :mod:`ftgn.modeling.kernel_settings` makes one machine sum as the others
would. This trains the demo's model (``configs/demo.json``, the Makefile's command) and scores it
under each setting, and rebuilds the demo cache with every kernel lowered, then prints whether
the printed tables and the shard bytes are the same. Results go to ``results/demo_kernels.json``;
a rerun skips the settings already there for the same dataset version and config.

Run ``make demo`` first (its ``demo/`` folder is reused): ``python -m bench.demo_kernels``.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import shutil
import subprocess
import sys
import time
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from rich.console import Console
from rich.table import Table

from ftgn.modeling.kernel_settings import kernel_settings, machine_record, setting_environ

ROOT = Path(__file__).resolve().parents[1]
SHOWN = ("minADE", "minFDE", "MR", "brier-minFDE")
console = Console()


def tree_digest(folder: Path) -> str:
    """sha256 over every shard file of a cache version (path and bytes), the manifest left out
    (it records the build's own paths)."""
    h = hashlib.sha256()
    for path in sorted(p for p in folder.rglob("*") if p.is_file()):
        rel = path.relative_to(folder).as_posix()
        if rel in ("manifest.json", "quarantine.jsonl") or rel.endswith(".lock"):
            continue
        h.update(rel.encode() + b"\0" + path.read_bytes())
    return h.hexdigest()


def train_and_score(bin_dir: Path, cache: Path, config: Path, run_dir: Path,
                    env: dict[str, str], shown_env: dict[str, str]) -> dict[str, Any]:  # fmt: skip
    """``make demo``'s train and eval commands on ``cache`` with ``env``: its record."""
    t0 = time.perf_counter()
    run([str(bin_dir / "ftgn"), "train", "--cache", str(cache), "--out", str(run_dir),
         "--config", str(config), "--val-max-scenes", "500", "--workers", "0", "--overwrite"],
        env)  # fmt: skip
    train_s = time.perf_counter() - t0
    out = run([str(bin_dir / "ftgn"), "eval", "--checkpoint", str(run_dir / "last.pt"),
               "--cache", str(cache), "--split", "val", "--json"], env)  # fmt: skip
    metrics = json.loads(out.stdout)
    return {"env": shown_env, "train_s": round(train_s, 1), "metrics": metrics,
            "table": table_cells(metrics), "cache": str(cache),
            "date": datetime.now(UTC).isoformat(timespec="seconds")}  # fmt: skip


def array_differences(a: Path, b: Path) -> dict[str, Any]:
    """Which shard arrays of two builds differ, in how many shards, and for the scenes' float
    fields by how much at most (``a`` and ``b``: version folders of the same inputs)."""
    import numpy as np

    from ftgn.pipeline.cache.read.split_reader import open_cache

    files: dict[str, int] = {}
    for path in sorted(p for p in a.rglob("*") if p.is_file() and "c" in p.relative_to(a).parts):
        rel = path.relative_to(a).parts
        other = b / path.relative_to(a)
        if not other.is_file() or other.read_bytes() != path.read_bytes():
            array = rel[rel.index("c") - 1]  # split/shard/<array>/c/<chunk key...>
            files[array] = files.get(array, 0) + 1
    scenes: dict[str, dict[str, float]] = {}
    for split in ("train", "val", "test"):
        sa, sb = open_cache(a, split), open_cache(b, split)
        for i in range(len(sa)):
            ra, rb = sa.scene(i), sb.scene(i)
            for field in ("rotation_rad", "origin_city_xy", "agent_xy", "lane_xy", "future_xy"):
                va, vb = np.asarray(getattr(ra, field)), np.asarray(getattr(rb, field))
                if va.tobytes() != vb.tobytes():
                    d = scenes.setdefault(field, {"scenes": 0, "max_abs": 0.0})
                    d["scenes"] += 1
                    d["max_abs"] = max(d["max_abs"], float(np.abs(va - vb).max()))
    return {"shards_per_array": files, "scenes_per_field": scenes}


def version_folder(cache: Path) -> Path:
    return cache / (cache / "LATEST").read_text().strip()


def run(cmd: list[str], env: dict[str, str]) -> subprocess.CompletedProcess[str]:
    res = subprocess.run(cmd, env=env, capture_output=True, text=True, cwd=ROOT)
    if res.returncode:
        raise SystemExit(f"{' '.join(cmd)} failed ({res.returncode}):\n{res.stdout}{res.stderr}")
    return res


def table_cells(metrics: dict[str, dict[str, float]]) -> dict[str, list[str]]:
    """What ``ftgn eval`` prints: each model's shown metrics to 3 decimals."""
    return {m: [f"{v[k]:.3f}" if k in v else "—" for k in SHOWN] for m, v in metrics.items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--demo", type=Path, default=ROOT / "demo")
    parser.add_argument("--config", type=Path, default=ROOT / "configs" / "demo.json")
    parser.add_argument("--out", type=Path, default=ROOT / "results" / "demo_kernels.json")
    parser.add_argument("--only", default="", help="comma-separated setting names")
    parser.add_argument(
        "--cost-steps",
        type=int,
        default=0,
        help="also time N demo steps in fp32 and fp64 (interleaved pairs)",
    )
    parser.add_argument("--cost-pairs", type=int, default=3)
    parser.add_argument(
        "--train-on-rebuilt",
        action="store_true",
        help="also train and score the demo on the cache rebuilt with every kernel lowered",
    )
    args = parser.parse_args()
    bin_dir = Path(sys.executable).parent
    cache, raw = args.demo / "cache", args.demo / "raw"
    if not (cache / "LATEST").is_file():
        raise SystemExit(f"{cache}: no demo cache; run make demo first")
    version = (cache / "LATEST").read_text().strip()
    config_text = args.config.read_text()
    machine = machine_record()  # another machine's settings are not this one's
    where = f"{machine['cpu_model']} {' '.join(machine['cpu_flags'])}"
    key = hashlib.sha256((version + config_text + where).encode()).hexdigest()[:16]
    results: dict[str, Any] = json.loads(args.out.read_text()) if args.out.is_file() else {}
    legacy = hashlib.sha256((version + config_text).encode()).hexdigest()[:16]
    same_machine = results.get("machine", {}).get("cpu_model") == machine["cpu_model"]
    if results.get("key") == legacy and same_machine:  # keyed before the machine was
        results["key"] = key
    if results.get("key") != key:
        results = {"key": key, "settings": {}}
    results.pop("cpu", None)  # an earlier version's name for "machine"
    results.update({
        "command": "python -m bench.demo_kernels", "dataset_version": version,
        "config": json.loads(config_text), "machine": machine,
        "what": "make demo's train + eval commands under each kernel setting; the cache rebuilt "
                "with every kernel lowered",
    })  # fmt: skip
    wanted = {s for s in args.only.split(",") if s}
    scratch = args.demo / "kernels"
    for setting in kernel_settings():
        if (wanted and setting.name not in wanted) or setting.name in results["settings"]:
            continue
        env = setting_environ(setting, dict(os.environ))
        console.print(f"[bold]{setting.name}[/] {setting.env or ''}")
        results["settings"][setting.name] = train_and_score(
            bin_dir, cache, args.config, scratch / setting.name, env, setting.env
        )
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(results, indent=1) + "\n")
    if "cache" not in results and not wanted:
        lowered = kernel_settings()[-1]
        rebuilt = scratch / "cache-all-lowered"
        shutil.rmtree(rebuilt, ignore_errors=True)
        run([str(bin_dir / "ftgn-prep"), "build-cache", str(raw), "--maps", str(raw / "map_files"),
             "--cache", str(rebuilt), "--workers", "2", "--augment-variants", "4"],
            setting_environ(lowered, dict(os.environ)))  # fmt: skip
        results["cache"] = {
            "setting": lowered.name, "env": lowered.env,
            "default_digest": tree_digest(version_folder(cache)),
            "lowered_digest": tree_digest(version_folder(rebuilt)),
            "same_version_id": version_folder(rebuilt).name == version,
        }  # fmt: skip
    if args.cost_steps and "cost" not in results:
        results["cost"] = precision_cost(bin_dir, cache, args.config, scratch, args.cost_steps,
                                         args.cost_pairs)  # fmt: skip
    rebuilt_cache = scratch / "cache-all-lowered"
    if args.train_on_rebuilt and "cache=all-lowered" not in results["settings"]:
        if not (rebuilt_cache / "LATEST").is_file():
            raise SystemExit("no rebuilt cache yet: run without --train-on-rebuilt first")
        results["settings"]["cache=all-lowered"] = train_and_score(
            bin_dir, rebuilt_cache, args.config, scratch / "on-rebuilt", dict(os.environ), {}
        )  # fmt: skip
        args.out.write_text(json.dumps(results, indent=1) + "\n")
    if "cache" in results and "differences" not in results["cache"]:
        rebuilt = scratch / "cache-all-lowered"
        if (rebuilt / "LATEST").is_file():
            results["cache"]["differences"] = array_differences(
                version_folder(cache), version_folder(rebuilt)
            )
    tables = {name: r["table"] for name, r in results["settings"].items()}
    first = next(iter(tables.values()), None)
    results["identical_tables"] = all(t == first for t in tables.values())
    if "cache" in results:
        c = results["cache"]
        results["identical_shards"] = c["default_digest"] == c["lowered_digest"]
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(results, indent=1) + "\n")
    show(results)


def precision_cost(bin_dir: Path, cache: Path, config: Path, scratch: Path, steps: int,
                   pairs: int) -> dict[str, Any]:  # fmt: skip
    """Seconds a step of the demo's training in fp32 and in fp64, pairs run back to back
    (fp32 first, then fp64) so that the machine's drift hits both alike; median of each
    run's steps after the first 5 (warm-up), from the run's own log."""
    data = json.loads(config.read_text())
    out: dict[str, Any] = {"steps": steps, "pairs": pairs, "fp32_s": [], "fp64_s": []}
    for _ in range(pairs):
        for precision in ("fp32", "fp64"):
            data["train"].update(precision=precision, max_steps=steps)
            cfg = scratch / f"cost-{precision}.json"
            cfg.parent.mkdir(parents=True, exist_ok=True)
            cfg.write_text(json.dumps(data))
            run_dir = scratch / f"cost-{precision}"
            run([str(bin_dir / "ftgn"), "train", "--cache", str(cache), "--out", str(run_dir),
                 "--config", str(cfg), "--val-split", "", "--workers", "0", "--overwrite"],
                dict(os.environ))  # fmt: skip
            rates = [json.loads(line)["scenes_per_s"]
                     for line in (run_dir / "metrics.jsonl").read_text().splitlines()
                     if '"train"' in line][5:]  # fmt: skip
            per_step = sorted(data["train"]["batch_size"] / r for r in rates)
            out[f"{precision}_s"].append(round(per_step[len(per_step) // 2], 4))
    out["ratio"] = [round(b / a, 3) for a, b in zip(out["fp32_s"], out["fp64_s"], strict=True)]
    return out


def show(results: dict[str, Any]) -> None:
    cpu = results["machine"]
    table = Table(title=f"make demo's table under each kernel setting ({cpu['cpu_model']}, "
                        f"{' '.join(cpu['cpu_flags'])}; {results['dataset_version']})")  # fmt: skip
    table.add_column("setting")
    for k in SHOWN:
        table.add_column(f"FTGN {k}₆", justify="right")
    table.add_column("train s", justify="right")
    for name, r in results["settings"].items():
        table.add_row(name, *r["table"]["FTGN"], f"{r['train_s']:.0f}")
    console.print(table)
    console.print(f"identical tables: {results['identical_tables']}")
    if "cost" in results:
        c = results["cost"]
        console.print(f"a demo step: fp32 {c['fp32_s']} s, fp64 {c['fp64_s']} s (x{c['ratio']})")
    if "identical_shards" in results:
        console.print(f"identical shard bytes with every kernel lowered: "
                      f"{results['identical_shards']}")  # fmt: skip
        if "differences" in results["cache"]:
            console.print(f"differences: {results['cache']['differences']}")


if __name__ == "__main__":
    main()
