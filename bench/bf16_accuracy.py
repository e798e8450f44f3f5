"""What bf16 training costs in accuracy: the same recipe, steps and seeds in fp32 and bf16.

Each seed trains twice, fp32 and bf16, on one synthetic cache (the same batches in the same
order: the data order depends on the seed alone), then both are scored on the same val scenes.
The comparison is ``ftgn ablate``'s (:mod:`ftgn.modeling.intervals`): per metric the mean and sd
over seeds, and bf16 - fp32 with its paired bootstrap interval over scenes and seeds. bf16 is
"within the intervals" where every interval holds 0: its effect is not told apart from the
noise of seeds and scenes. The training curves (mean loss per 10 steps) are kept too.

The runs go two at a time (``--jobs``), one thread each: a seed's fp32 and bf16 runs side by
side on the 2 cores. On a shared machine 2 OpenMP threads wait for each other: one dense step
of this width took 1.3 s on 1 thread and 4.0 s on 2 (load 6). A rerun (after an interruption)
scores the runs already finished in ``--work`` without training them again (``"reused"``).

Usage: ``python -m bench.bf16_accuracy [--scenes 1500] [--steps 200] [--seeds 2]``; writes
``results/bf16_accuracy.json``. The defaults (hidden 64, batch 32 and lr 1e-3 of
``configs/table1.json``) aim at ~10-15 min on 2 cores with bf16 instructions.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import shlex
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from bench import model_bench, pipeline_bench
from ftgn.modeling.checkpoints import load_checkpoint, model_from_checkpoint
from ftgn.modeling.evaluate import scene_scores
from ftgn.modeling.intervals import RESAMPLES, compare_models
from ftgn.modeling.kernel_settings import machine_record
from ftgn.modeling.model import ModelConfig
from ftgn.modeling.run.log import METRICS, read_jsonl
from ftgn.modeling.steps import scene_steps
from ftgn.modeling.train import train
from ftgn.modeling.train_config import TrainConfig
from ftgn.pipeline.cache.read.split_reader import open_cache
from ftgn.pipeline.config import to_dict

SHOWN = ("minADE", "minFDE", "MR", "brier-minFDE")
PRECISIONS = ("fp32", "bf16")
CURVE_EVERY = 10


def curve(run_dir: Path) -> dict[str, Any]:
    """The run's training loss, mean per ``CURVE_EVERY`` steps, and its median step time
    (loading included, from ``metrics.jsonl``'s scenes/s)."""
    records = [r for r in read_jsonl(run_dir / METRICS) if r.get("kind") == "train"]
    total = np.array([r["loss/total"] for r in records], np.float64)
    n = len(total) // CURVE_EVERY * CURVE_EVERY
    means = total[:n].reshape(-1, CURVE_EVERY).mean(axis=1) if n else total
    rates = sorted(float(r["scenes_per_s"]) for r in records[2:]) or [float("nan")]
    return {"every": CURVE_EVERY, "loss_total": [round(float(x), 5) for x in means],
            "last_20_steps_mean": float(total[-20:].mean()),
            "median_scenes_per_s": rates[len(rates) // 2]}  # fmt: skip


def train_and_score(cache: Path, out: Path, model: ModelConfig, tc: TrainConfig,
                    val_max_scenes: int | None) -> dict[str, Any]:  # fmt: skip
    """One run, then its per-scene scores on the val split. A run folder that holds this run
    finished (a rerun after an interruption) is scored again, not trained again."""
    done = out / "train_seconds.json"
    want = json.loads(json.dumps({"model": to_dict(model), "train": to_dict(tc)}))
    reused = done.is_file() and json.loads(done.read_text())["configs"] == want
    if reused:
        seconds = float(json.loads(done.read_text())["seconds"])
    else:
        t0 = time.perf_counter()
        train(cache_root=cache, split="train", val_split=None, run_dir=out, model_config=model,
              train_config=tc, overwrite=True)  # fmt: skip
        seconds = time.perf_counter() - t0
        done.write_text(json.dumps({"configs": want, "seconds": seconds}))
    trained = model_from_checkpoint(load_checkpoint(out / "last.pt")).eval()
    ids, metrics = scene_scores(trained, open_cache(cache, "val"), max_scenes=val_max_scenes)
    return {"ids": ids, "metrics": metrics, "train_s": seconds, "curve": curve(out),
            "trained_by_an_earlier_invocation": reused}  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--scenes", type=int, default=1500, help="synthetic scenes (80%% train)")
    parser.add_argument("--profile", default="dense", help="synth profile (dense, demo)")
    parser.add_argument("--steps", type=int, default=200, help="optimizer steps per run")
    parser.add_argument("--seeds", type=int, default=2)
    parser.add_argument("--hidden", type=int, default=64)
    parser.add_argument("--batch-size", type=int, default=32)
    parser.add_argument("--lr", type=float, default=1e-3)
    parser.add_argument("--threads", type=int, default=1, help="torch threads of each run")
    parser.add_argument("--jobs", type=int, default=2, help="runs at a time")
    parser.add_argument("--val-max-scenes", type=int, default=None)
    parser.add_argument("--work", type=Path, default=Path(".bench"))
    parser.add_argument("--out", type=Path, default=Path("results/bf16_accuracy.json"))
    args = parser.parse_args()
    args.work.mkdir(parents=True, exist_ok=True)
    raw = pipeline_bench.ensure_data(args.work, args.scenes, profile=args.profile)
    cache = model_bench.ensure_cache(raw, args.work)
    split = open_cache(cache, "train")
    steps = scene_steps(split)
    model = ModelConfig(hidden=args.hidden, obs_steps=steps.obs_steps,
                        future_steps=steps.future_steps)  # fmt: skip
    per_scene: dict[str, list[dict[str, Any]]] = {p: [] for p in PRECISIONS}
    runs: dict[str, list[dict[str, Any]]] = {p: [] for p in PRECISIONS}
    scene_ids: list[str] | None = None
    jobs = [(seed, precision) for seed in range(args.seeds) for precision in PRECISIONS]
    spawn = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=args.jobs, mp_context=spawn) as pool:
        futures = []
        for seed, precision in jobs:  # a seed's two runs side by side: the same load on both
            tc = TrainConfig(batch_size=args.batch_size, lr=args.lr, max_steps=args.steps,
                             seed=seed, threads=args.threads, num_workers=0,
                             log_every=10**9, precision=precision)  # fmt: skip
            run_dir = args.work / "bf16-accuracy" / f"{precision}-seed-{seed}"
            futures.append(pool.submit(train_and_score, cache, run_dir, model, tc,
                                       args.val_max_scenes))  # fmt: skip
        for (seed, precision), future in zip(jobs, futures, strict=True):
            r = future.result()
            if scene_ids is not None and r["ids"] != scene_ids:
                raise RuntimeError("the runs were scored on other scenes")
            scene_ids = r["ids"]
            per_scene[precision].append(r["metrics"])
            runs[precision].append({"seed": seed, "train_s": round(r["train_s"], 1),
                                    "curve": r["curve"],
                                    "reused": r["trained_by_an_earlier_invocation"]})  # fmt: skip
            print(f"seed {seed}, {precision}: {args.steps} steps in {r['train_s']:.0f} s, "
                  f"last-20-step loss {r['curve']['last_20_steps_mean']:.4f}", flush=True)  # fmt: skip
    comparison = compare_models(per_scene, "fp32", SHOWN)
    intervals = comparison["bf16"]["vs_reference"]
    assert isinstance(intervals, dict)
    within = all(d["low"] <= 0.0 <= d["high"] for d in intervals.values())
    results = {
        "command": shlex.join(["python", "-m", "bench.bf16_accuracy", *sys.argv[1:]]),
        "date": datetime.now(UTC).isoformat(timespec="seconds"), "machine": machine_record(),
        "dataset_version": split.version_id,
        "data": {"profile": args.profile, "synth_scenes": args.scenes,
                 "train_scenes": len(split), "dataset_version": split.version_id,
                 "val_scenes": len(scene_ids or [])},
        "model_config": to_dict(model), "steps": args.steps, "seeds": args.seeds,
        "batch_size": args.batch_size, "lr": args.lr, "threads": args.threads, "jobs": args.jobs,
        "resamples": RESAMPLES, "level": 0.95, "reference": "fp32",
        "metrics": comparison, "bf16_within_intervals": within, "runs": runs,
    }  # fmt: skip
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(results, indent=1) + "\n")
    for m in SHOWN:
        a, b = (comparison[p]["metrics"][m] for p in PRECISIONS)
        d = intervals[m]
        print(f"{m:>13}: fp32 {a['mean']:.4f} ± {a['sd']:.4f}, bf16 {b['mean']:.4f} ± "
              f"{b['sd']:.4f}; bf16 - fp32 {d['difference']:+.4f} "
              f"[{d['low']:+.4f}, {d['high']:+.4f}]")  # fmt: skip
    verdict = "within" if within else "NOT within"
    print(f"bf16 is {verdict} the intervals; saved {args.out}")


if __name__ == "__main__":
    main()
