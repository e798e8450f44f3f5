"""The bf16 training step against fp32 (issue #32, part 1), as a results file the docs render.

One process trains two models of the same initial weights on the same batches, a step of each
in turn (``bench.model_bench.STEP``: a busy machine slows both alike): the full model at its
default width, batch 64, 2 threads, on the dense profile (the file records what STEP ran). It writes ``results/bf16_step.json`` with
the min/median/max of both precisions (the first 2 steps left out), the target (≤ 1.0 s) and
the official step it is compared with. On a CPU without bf16 instructions it writes nothing
and says so: torch would emulate bf16 there.

Usage: ``python -m bench.bf16_step [--scenes 1500] [--steps 20] [--work .bench]``.
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
from datetime import UTC, datetime
from pathlib import Path

from bench import model_bench, pipeline_bench
from ftgn.modeling.kernel_settings import machine_record
from ftgn.pipeline.cache.read.split_reader import open_cache


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--scenes", type=int, default=1500, help="synthetic dense scenes")
    parser.add_argument("--steps", type=int, default=20, help="timed steps of each precision")
    parser.add_argument("--work", type=Path, default=Path(".bench"))
    parser.add_argument("--out", type=Path, default=Path("results/bf16_step.json"))
    args = parser.parse_args()
    flags = model_bench.bf16_flags()
    if not flags:
        print("skipped: this CPU has no bf16 instructions (avx512_bf16, amx_bf16); nothing written")
        return
    args.work.mkdir(parents=True, exist_ok=True)
    raw = pipeline_bench.ensure_data(args.work, args.scenes, profile="dense")
    root = model_bench.ensure_cache(raw, args.work)
    r = model_bench._child(model_bench.STEP, str(root), str(args.steps), "fp32,bf16", "cpu")
    results = {
        "command": shlex.join(["python", "-m", "bench.bf16_step", *sys.argv[1:]]),
        "date": datetime.now(UTC).isoformat(timespec="seconds"),
        "machine": machine_record(),
        "dataset_version": open_cache(root, "train").version_id,
        "profile": "dense", "synth_scenes": args.scenes, "batch_size": r["batch_size"],
        "threads": r["threads"], "hidden": r["hidden"], "steps": args.steps, "bf16_flags": flags,
        "spread": r["spread"], "nodes": r["nodes"],
        "target_s": model_bench.BF16_TARGETS["dense"], "official_step_s": model_bench.OFFICIAL_STEP_S,
    }  # fmt: skip
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(results, indent=1) + "\n")
    for p, s in r["spread"].items():
        print(f"{p}: min/median/max {s['min_s']:.2f}/{s['median_s']:.2f}/{s['max_s']:.2f} s")
    print(f"saved {args.out}")


if __name__ == "__main__":
    main()
