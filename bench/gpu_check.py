"""``make gpu-check``: what a CUDA GPU does with ftgn, in one run of under 8 minutes.

Prints one table and writes ``results/gpu_check.json``:

- the model on CUDA equals the CPU at batch 1: the golden scenes' trajectories (Table 1 rows 1,
  7 and 7-residual, fp32, TF32 off) against the float64 reference of ``tests/data/golden``,
  within the same float32 budget the CPU is held to (``tests/test_golden.py``);
- one DDP step over NCCL (2 processes with 2 GPUs, else 1), fp32 and bf16: the ranks' weights
  equal after it;
- training steps/s at batch 64 and 128, fp32 and bf16, with peak GPU memory;
- how many loader workers keep the GPU fed: a step's wait for its batch with 0/2/4/8 workers.

Where there is no GPU it prints one line and exits 0. It makes its own small dense dataset
(synth + build-cache, in a temporary folder): the GPU machine may be bare.
Usage: ``python -m bench.gpu_check [--scenes 2400] [--out results/gpu_check.json]``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import sys
import tempfile
import time
from datetime import UTC, datetime
from functools import partial
from pathlib import Path
from typing import Any

import torch

ROOT = Path(__file__).resolve().parents[1]
GOLDEN_ROWS = ("row1", "row7", "row7-residual")
WORKERS = (0, 2, 4, 8)
FED = 0.05
"""The GPU counts as fed when a step waits for its batch less than this fraction of its time."""
PORT = 29531


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def _skip_line() -> str | None:
    """Why this check cannot run here, in one line; None where it can."""
    if not torch.cuda.is_available():
        build = "a CPU-only build" if torch.version.cuda is None else f"CUDA {torch.version.cuda}"
        return (f"gpu-check: skipped, no CUDA GPU here (torch {torch.__version__}, {build}: "
                "torch.cuda.is_available() is False)")  # fmt: skip
    try:
        import ftgn.modeling.train  # noqa: F401  # the package-dir mapping needs an install
    except ImportError as exc:
        return f"gpu-check: cannot run, ftgn is not installed ({exc}): pip install -e . first"
    return None


def make_data(work: Path, scenes: int) -> Path:
    """A dense synthetic dataset and its cache (train + val, 2 augmentation variants)."""
    from ftgn.pipeline.av1.synth import SynthConfig, write_dataset
    from ftgn.pipeline.cache.builder.driver import build_cache
    from ftgn.pipeline.config import AugmentConfig, CacheConfig

    workers = min(8, os.cpu_count() or 1)
    raw, cache = work / "raw", work / "cache"
    write_dataset(raw, SynthConfig.of_profile("dense", scenes=scenes, seed=0), workers=workers)
    build_cache(raw, raw / "map_files", cache, splits=["train", "val"], workers=workers,
                config=CacheConfig(augment=AugmentConfig(variants=2)))  # fmt: skip
    return cache


def check_golden(device: torch.device, work: Path) -> dict[str, Any]:
    """Batch-of-one trajectories on CUDA and on the CPU against ``model64.npz``, each held to
    ``tests/test_golden.py``'s float32 budget of the row."""
    import numpy as np

    sys.path.insert(0, str(ROOT / "tests"))
    import golden_lib as g

    from ftgn.modeling.collate import collate
    from ftgn.modeling.model import build_model

    samples = g.golden_samples(g.build_av1_scenes(g.unpack_inputs(work / "golden")))
    budget = json.loads((g.GOLDEN / "model_budget.json").read_text())["budget"]
    reference = np.load(g.GOLDEN / "model64.npz")
    rows: dict[str, Any] = {}
    for name in GOLDEN_ROWS:
        config = g.MODEL_CONFIGS[name]
        model = build_model(config)
        g.golden_weights(model)
        model.to(device).eval()
        with torch.no_grad():
            cuda = np.stack([model(collate([s], config).to(device)).trajectories[0].cpu().numpy()
                             for s in samples])  # fmt: skip
        cpu = np.stack(g.single_scene_trajectories(name, samples))
        want = reference[f"{name}/trajectories"]
        allowed = max(budget[f"{name}/single"], g.FLOAT32_RTOL * float(np.abs(want).max()))
        rows[name] = {"cuda_vs_fp64": float(np.abs(cuda - want).max()),
                      "cpu_vs_fp64": float(np.abs(cpu - want).max()),
                      "cuda_vs_cpu": float(np.abs(cuda - cpu).max()), "budget": allowed,
                      "scenes": len(samples)}  # fmt: skip
        rows[name]["ok"] = rows[name]["cuda_vs_fp64"] <= allowed
    return rows


def _loader(cache: Path | str, batch_size: int, workers: int, rank: int = 0,
            world: int = 1) -> Any:  # fmt: skip
    """``ftgn train``'s loader over the cache's train split (augmented, seed 0)."""
    from ftgn.modeling.collate import collate
    from ftgn.modeling.data import ShardStream, make_loader
    from ftgn.modeling.model import ModelConfig
    from ftgn.pipeline.cache.read.split_reader import open_cache

    stream = ShardStream(open_cache(cache, "train"), seed=0, augment=True, rank=rank,
                         world_size=world)  # fmt: skip
    return make_loader(stream, batch_size, workers, partial(collate, config=ModelConfig()))


def _batches(cache: Path, batch_size: int, n: int) -> list[Any]:
    loader, out = _loader(cache, batch_size, 4), []
    while len(out) < n:  # another epoch if one is not enough
        out.extend(b for _, b in zip(range(n - len(out)), loader, strict=False))
    return out


def _stepper(device: torch.device, precision: str) -> Any:
    """A training step (as ``modeling.train.train_step``) of a fresh full model."""
    from ftgn.modeling.model import ModelConfig, build_model
    from ftgn.modeling.model.bf16 import precision_forward

    torch.manual_seed(0)
    model = build_model(ModelConfig()).to(device)
    opt = torch.optim.Adam(model.parameters(), lr=1e-4)

    def step(batch: Any) -> float:
        batch = batch.to(device)
        loss = model.loss(batch, precision_forward(model, batch, precision))["total"]
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        return float(loss.detach())

    return step


def check_speed(device: torch.device, cache: Path, warm: int = 3, timed: int = 10) -> list[Any]:
    """Steps/s (median of ``timed`` after ``warm``; the batch's copy to the GPU included, as in
    training) and the peak memory of each batch size and precision, on the same batches."""
    rows = []
    for batch_size in (64, 128):
        batches = _batches(cache, batch_size, warm + timed)
        for precision in ("fp32", "bf16"):
            step = _stepper(device, precision)
            if device.type == "cuda":
                torch.cuda.reset_peak_memory_stats(device)
            times = []
            for b in batches:
                _sync(device)
                t0 = time.perf_counter()
                loss = step(b)
                _sync(device)
                times.append(time.perf_counter() - t0)
            peak = torch.cuda.max_memory_allocated(device) if device.type == "cuda" else 0
            median = statistics.median(times[warm:])
            rows.append({"batch": batch_size, "precision": precision, "steps_per_s": 1 / median,
                         "step_s": {"min": min(times[warm:]), "median": median,
                                    "max": max(times[warm:])},
                         "peak_gb": peak / 1e9, "loss_finite": math.isfinite(loss)})  # fmt: skip
    return rows


def check_feed(device: torch.device, cache: Path, precision: str, steps: int = 20) -> list[Any]:
    """The wait for each batch per loader worker count, while the GPU trains in ``precision``
    (the faster one: the hardest to feed)."""
    rows = []
    for workers in WORKERS:
        loader = _loader(cache, 64, workers)
        step, it = _stepper(device, precision), iter(loader)
        waits, totals = [], []
        for i in range(steps + 3):  # the first 3: workers start, batches queue
            t0 = time.perf_counter()
            try:
                batch = next(it)
            except StopIteration:
                it = iter(loader)
                batch = next(it)
            t1 = time.perf_counter()
            step(batch)
            _sync(device)
            if i >= 3:
                waits.append(t1 - t0)
                totals.append(time.perf_counter() - t0)
        share = sum(waits) / sum(totals)
        rows.append({"workers": workers, "wait_ms": 1e3 * statistics.mean(waits),
                     "step_ms": 1e3 * statistics.mean(totals), "wait_share": share,
                     "fed": share < FED})  # fmt: skip
    return rows


def _ddp_rank(rank: int, world: int, cache: str, out: str, cuda: bool) -> None:
    """One rank of :func:`check_ddp`: NCCL and DDP as ``modeling.distributed`` sets them up
    (DDP even for one process), one step per precision, then the spread of a weight checksum
    over the ranks."""
    import torch.distributed as dist
    from torch import nn

    from ftgn.modeling.model import ModelConfig, build_model
    from ftgn.modeling.model.bf16 import precision_forward

    device = torch.device(f"cuda:{rank}") if cuda else torch.device("cpu")
    if cuda:
        torch.cuda.set_device(rank)
    dist.init_process_group("nccl" if cuda else "gloo", init_method=f"tcp://127.0.0.1:{PORT}",
                            rank=rank, world_size=world)  # fmt: skip
    batch = next(iter(_loader(cache, 32, 0, rank, world)))
    result: dict[str, Any] = {"world_size": world, "backend": dist.get_backend()}
    for precision in ("fp32", "bf16"):
        torch.manual_seed(0)
        core = build_model(ModelConfig()).to(device)
        model = nn.parallel.DistributedDataParallel(core, device_ids=[rank] if cuda else None,
                                                    find_unused_parameters=True)  # fmt: skip
        opt = torch.optim.Adam(core.parameters(), lr=1e-4)
        t0 = time.perf_counter()
        b = batch.to(device)
        loss = core.loss(b, precision_forward(model, b, precision))["total"]
        loss.backward()
        opt.step()
        _sync(device)
        seconds = time.perf_counter() - t0
        check = torch.stack([p.detach().double().sum() for p in core.parameters()]).sum()
        spread = torch.stack([check, -check])
        dist.all_reduce(spread, op=dist.ReduceOp.MAX)  # max and -min over the ranks
        result[precision] = {"loss": float(loss.detach()), "step_s": seconds,
                             "weights_spread": float(spread.sum())}  # fmt: skip
    if rank == 0:
        Path(out).write_text(json.dumps(result))
    dist.destroy_process_group()


def check_ddp(device: torch.device, cache: Path, work: Path) -> dict[str, Any]:
    import torch.multiprocessing as mp

    from bench.gpu_check import _ddp_rank  # by module name: the spawned ranks import it

    cuda = device.type == "cuda"
    world, out = min(2, torch.cuda.device_count()) if cuda else 1, work / "ddp.json"
    mp.spawn(_ddp_rank, args=(world, str(cache), str(out), cuda), nprocs=world, join=True)
    result: dict[str, Any] = json.loads(out.read_text())
    result["ok"] = all(result[p]["weights_spread"] == 0.0 for p in ("fp32", "bf16"))
    return result


def table(results: dict[str, Any]) -> list[tuple[str, str, str]]:
    rows = []
    for name, r in results["golden"].items():
        rows.append((f"CUDA = CPU at batch 1, {name}", "ok" if r["ok"] else "FAILED",
                     f"max |CUDA - fp64| {r['cuda_vs_fp64']:.1e} (CPU {r['cpu_vs_fp64']:.1e}, "
                     f"budget {r['budget']:.1e}); |CUDA - CPU| {r['cuda_vs_cpu']:.1e}; "
                     f"{r['scenes']} scenes, fp32, TF32 off"))  # fmt: skip
    d = results["ddp"]
    rows.append((f"DDP step over {d['backend']}, {d['world_size']} process(es)",
                 "ok" if d["ok"] else "FAILED",
                 "; ".join(f"{p}: {d[p]['step_s']:.2f} s, loss {d[p]['loss']:.3f}, weights "
                           f"spread {d[p]['weights_spread']:.1e}" for p in ("fp32", "bf16"))))  # fmt: skip
    for r in results["speed"]:
        s = r["step_s"]
        rows.append((f"training, batch {r['batch']}, {r['precision']}",
                     f"{r['steps_per_s']:.1f} steps/s",
                     f"step min/median/max {s['min'] * 1e3:.0f}/{s['median'] * 1e3:.0f}/"
                     f"{s['max'] * 1e3:.0f} ms; peak GPU memory {r['peak_gb']:.2f} GB"))  # fmt: skip
    for r in results["feed"]:
        rows.append((f"loader, {r['workers']} workers ({results['feed_precision']})",
                     f"{r['wait_share']:.0%} waiting",
                     f"wait {r['wait_ms']:.0f} ms of a {r['step_ms']:.0f} ms step; "
                     f"{'fed' if r['fed'] else 'starved'} (< {FED:.0%} waiting is fed)"))  # fmt: skip
    fed = results["workers_that_feed"]
    rows.append(("loader workers that keep the GPU fed", "none" if fed is None else str(fed),
                 f"the fewest of {'/'.join(map(str, WORKERS))} with < {FED:.0%} of a step "
                 "spent waiting for its batch"))  # fmt: skip
    return rows


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--scenes", type=int, default=2400, help="dense synthetic scenes")
    parser.add_argument("--out", type=Path, default=ROOT / "results" / "gpu_check.json")
    dry = "run every check on the CPU, 1-2 steps each (gloo for DDP): tests this script"
    parser.add_argument("--cpu-dry-run", action="store_true", help=dry)
    args = parser.parse_args()
    skip = None if args.cpu_dry_run else _skip_line()
    if skip is not None:
        print(skip)
        return 0
    from bench.run import show
    from ftgn.modeling.kernel_settings import machine_record

    torch.backends.cuda.matmul.allow_tf32 = False  # fp32 is fp32: the equality and the timings
    torch.backends.cudnn.allow_tf32 = False
    device = torch.device("cpu" if args.cpu_dry_run else "cuda:0")
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="ftgn-gpu-check-") as tmp:
        work = Path(tmp)
        cache = make_data(work, args.scenes)
        results: dict[str, Any] = {"data_s": time.perf_counter() - t0}
        results["golden"] = check_golden(device, work)
        results["ddp"] = check_ddp(device, cache, work)
        warm, timed = (1, 1) if args.cpu_dry_run else (3, 10)
        results["speed"] = check_speed(device, cache, warm, timed)
        fastest = min(results["speed"], key=lambda r: r["step_s"]["median"] * 64 / r["batch"])
        results["feed_precision"] = fastest["precision"]
        steps = 2 if args.cpu_dry_run else 20
        results["feed"] = check_feed(device, cache, fastest["precision"], steps)
    fed, cuda = [r["workers"] for r in results["feed"] if r["fed"]], device.type == "cuda"
    results.update(
        date=datetime.now(UTC).isoformat(timespec="seconds"), seconds=time.perf_counter() - t0,
        command=f"python -m bench.gpu_check {' '.join(sys.argv[1:])}".strip(),
        machine={**machine_record(), "gpu": torch.cuda.get_device_name(0) if cuda else "none",
                 "gpus": torch.cuda.device_count(), "cuda": torch.version.cuda, "tf32": False},
        data={"profile": "dense", "scenes": args.scenes}, workers_that_feed=min(fed, default=None),
    )  # fmt: skip
    show(f"gpu-check on {results['machine']['gpu']} ({results['seconds']:.0f} s)", table(results))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(results, indent=1) + "\n")
    print(f"saved {args.out}")
    return 0 if results["ddp"]["ok"] and all(r["ok"] for r in results["golden"].values()) else 1


if __name__ == "__main__":
    sys.exit(main())
