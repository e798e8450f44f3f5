"""Modeling benchmarks: loader throughput and RSS, training step time and peak RSS on CPU."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

Row = tuple[str, str, str]

OFFICIAL_STEP_S = 8.3
"""Official FTGN, batch 64, this machine (task statement)."""
OFFICIAL_RSS_GB = 9.4


def ensure_cache(raw: Path, work: Path) -> Path:
    """A train+val cache with 4 augmentation variants (built once, then reused)."""
    root = work / f"model-cache-{raw.name}"
    if not (root / "LATEST").is_file():
        from ftgn.pipeline.cache.builder.driver import build_cache
        from ftgn.pipeline.config import AugmentConfig, CacheConfig

        build_cache(raw, raw / "map_files", root, splits=["train", "val"], workers=2,
                    config=CacheConfig(augment=AugmentConfig(variants=4)))  # fmt: skip
    return root


def _child(code: str, *args: str) -> dict:
    res = subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True)
    if res.returncode != 0:
        raise RuntimeError(res.stderr[-2000:])
    return json.loads(res.stdout.strip().splitlines()[-1])


LOADER = """
import json, os, sys, time
from functools import partial
from ftgn.modeling.collate import collate
from ftgn.modeling.data import ShardStream, make_loader
from ftgn.modeling.model import ModelConfig
from ftgn.pipeline.cache.read.split_reader import open_cache
root, workers, n = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
stream = ShardStream(open_cache(root, "train"), seed=0, augment=True)
loader = make_loader(stream, 64, workers, collate_fn=partial(collate, config=ModelConfig()))
it = iter(loader); next(it)
t0 = time.perf_counter(); seen = 0; nodes = []
for batch in it:
    seen += batch.batch_size
    nodes.append(int(batch.max_nodes))
    if seen >= n: break
dt = time.perf_counter() - t0
t1 = time.perf_counter(); batch.step_mask; mask_s = time.perf_counter() - t1
for _ in it: pass  # the rest of the first epoch
t2 = time.perf_counter(); steady = 0
for b in loader:  # the next epoch, its first batch included: heaps and caches warm
    steady += b.batch_size
    if steady >= n: break
steady_rate = steady / (time.perf_counter() - t2)
def peak_rss_mb(pid):  # VmHWM: the process's peak resident set
    for line in open(f"/proc/{pid}/status"):
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024
def children():  # the loader's worker processes, alive (persistent workers) until we exit
    me = str(os.getpid())
    for d in os.listdir("/proc"):
        try:
            if d.isdigit() and open(f"/proc/{d}/stat").read().rsplit(")", 1)[1].split()[1] == me:
                yield int(d)
        except OSError:
            pass
print(json.dumps({"rate": seen / dt, "steady_rate": steady_rate, "nodes": nodes, "mask_s": mask_s, "rss_mb": peak_rss_mb(os.getpid()),
                  "worker_rss_mb": [peak_rss_mb(p) for p in children()]}))
"""

SHARD_READ = """
import json, sys, time
from ftgn.pipeline.cache.read.split_reader import open_cache
root, repeats = sys.argv[1], int(sys.argv[2])
per_scene = []
for _ in range(repeats):
    split = open_cache(root, "train")  # a fresh reader: no shard decoded yet
    t0 = time.perf_counter()
    for j in range(split.num_shards):
        split.read_shard(j)
    per_scene.append((time.perf_counter() - t0) / len(split))
print(json.dumps({"us": sorted(per_scene)[len(per_scene) // 2] * 1e6, "scenes": len(split),
                  "shards": split.num_shards}))
"""

STEP = """
import json, resource, sys, time
from functools import partial
import torch
torch.set_num_threads(2)
from ftgn.modeling.collate import collate
from ftgn.modeling.data import ShardStream, make_loader
from ftgn.modeling.model import ModelConfig, build_model, count_parameters
from ftgn.modeling.model.bf16 import precision_forward
from ftgn.pipeline.cache.read.split_reader import open_cache
root, steps, precisions, device = sys.argv[1], int(sys.argv[2]), sys.argv[3].split(","), torch.device(sys.argv[4])
flags = sys.argv[5:]  # "recompute", "batch=N"
recompute = "recompute" in flags
batch_size = int(next((f[6:] for f in flags if f.startswith("batch=")), 64))
sync = torch.cuda.synchronize if device.type == "cuda" else (lambda: None)
cfg = ModelConfig()
stream = ShardStream(open_cache(root, "train"), seed=0, augment=True)
batches = []
for b in make_loader(stream, batch_size, 0, collate_fn=partial(collate, config=cfg)):
    batches.append(b)
    if len(batches) == steps + 2: break
models = {}
for p in precisions:  # one model per precision, the same initial weights
    torch.manual_seed(0)
    m = build_model(cfg).recompute_memory(recompute).to(device)
    models[p] = (m, torch.optim.Adam(m.parameters(), lr=1e-4))
model, opt = models[precisions[0]]
def step(b, p):
    m, o = models[p]
    loss = m.loss(b, precision_forward(m, b, p))["total"]
    o.zero_grad(); loss.backward(); o.step()
times = {p: [] for p in precisions}
for b in batches:
    b = b.to(device); sync()
    for p in precisions:  # interleaved: each batch in every precision, back to back
        t0 = time.perf_counter()
        step(b, p); sync()
        times[p].append(time.perf_counter() - t0)
spread = {p: {"min_s": min(t[2:]), "median_s": sorted(t[2:])[len(t[2:]) // 2], "max_s": max(t[2:])}
          for p, t in times.items()}
steady = sorted(times[precisions[0]][2:])
q = lambda f: steady[min(len(steady) - 1, int(f * len(steady)))]
rss_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
flops = rate = None
if device.type == "cpu" and precisions == ["fp32"] and not recompute:  # the arithmetic floor
    from bench.flops import count_flops, matmul_rate
    def one_step(b=batches[2]):
        loss = model.loss(b, model(b))["total"]
        opt.zero_grad(); loss.backward(); opt.step()
    flops, rate = count_flops(one_step), matmul_rate()
print(json.dumps({"median_s": q(0.5), "p25_s": q(0.25), "p75_s": q(0.75), "first_s": times[precisions[0]][0], "params": count_parameters(model),
                  "nodes": [int(b.max_nodes) for b in batches[2:]], "rss_mb": rss_mb, "spread": spread,
                  "batch_size": batch_size, "threads": torch.get_num_threads(), "hidden": cfg.hidden,
                  "flops": flops, "matmul_flop_s": rate, "counted_step_s": times[precisions[0]][2], "counted_nodes": int(batches[2].max_nodes)}))
"""


def _nodes(nodes: list[int]) -> str:
    """The padded node count N per batch, as the rows print it next to a timing."""
    return (
        f"N = {min(nodes)}–{max(nodes)} nodes per batch (median {sorted(nodes)[len(nodes) // 2]})"
    )


def _worker_rss(r: dict) -> float:
    """Peak RSS of the process that made the batches: the largest worker's, or the loading
    process's own with no workers."""
    return max(r["worker_rss_mb"], default=r["rss_mb"])


def bench_loader(raw: Path, work: Path, small_raw: Path | None = None) -> list[Row]:
    root = ensure_cache(raw, work)
    rows: list[Row] = []
    mask_s = []
    full_rss = None
    for workers in (0, 1, 2):
        r = _child(LOADER, str(root), str(workers), "2048")
        mask_s.append(r["mask_s"])
        if workers:
            full_rss = _worker_rss(r)
            rss = (f"peak RSS per worker {', '.join(f'{m:,.0f}' for m in r['worker_rss_mb'])} MB, "
                   f"main process {r['rss_mb']:,.0f} MB")  # fmt: skip
        else:
            rss = f"peak RSS {r['rss_mb']:,.0f} MB"
        rows.append((f"loader, {workers} worker(s)",
                     f"{r['rate']:,.0f} / {r['steady_rate']:,.0f} scenes/s",
                     f"the first epoch (after its first batch) / the next whole epoch (heaps and "
                     f"caches warm); vectorize + augment + collate at batch 64; {rss}; "
                     f"{_nodes(r['nodes'])}; target (dense) ≥ 3,000 per worker"))  # fmt: skip
    if small_raw is not None and full_rss is not None:
        r = _child(LOADER, str(ensure_cache(small_raw, work)), "2", "2048")
        rows.append(("loader: peak worker RSS, 10× smaller dataset", f"{_worker_rss(r):,.0f} MB",
                     f"vs {full_rss:,.0f} MB at full size (2 workers): bounded by the shards a "
                     "worker decodes and its shuffle buffer, not by the dataset"))  # fmt: skip
    r = _child(SHARD_READ, str(root), "5")
    rows.append(("reading a shard: checksums + decode, per scene", f"{r['us']:.0f} µs",
                 f"median of 5 passes over the {r['shards']} train shards ({r['scenes']:,} "
                 "scenes), every shard verified against the manifest; part of each loader row"))  # fmt: skip
    rows.append(("dense adjacency + step mask of one batch, on the consumer (CPU)",
                 f"{min(mask_s) * 1e3:.0f} ms", "Batch.step_mask: made where the batch is used "
                 "(a GPU, in training), so not in the loader rows"))  # fmt: skip
    return rows


def bf16_flags() -> list[str]:
    """This CPU's bf16 instructions (AVX-512 BF16, AMX); empty where torch emulates bf16 (20
    dense autocast steps took over 9 minutes on an AMD Zen 3) or /proc/cpuinfo is unreadable."""
    from ftgn.modeling.kernel_settings import cpu_flags

    return sorted({"avx512_bf16", "amx_bf16"} & cpu_flags())


BF16_TARGETS = {"dense": 1.0}
"""Issue #32: seconds a bf16 step at batch 64 on the dense profile, 2 threads, on a CPU with
bf16 instructions."""


def _bf16_row(root: Path, steps: int, profile: str) -> Row:
    """bf16 next to fp32 on the same batches, interleaved in one process (a busy machine slows
    both alike), with its target, or why it is skipped."""
    label, target = "training step in bf16, batch 64 (CPU)", BF16_TARGETS.get(profile)
    goal = f"target ≤ {target} s (issue #32)" if target else "no target on this profile"
    if not bf16_flags():
        return (label, "skipped", "this CPU has no bf16 instructions (avx512_bf16, amx_bf16): "
                f"torch would emulate them, far slower than fp32; {goal}")  # fmt: skip
    r = _child(STEP, str(root), str(steps), "fp32,bf16", "cpu")
    b, f = r["spread"]["bf16"], r["spread"]["fp32"]
    verdict = "" if target is None else (": met" if b["median_s"] <= target else ": not met")
    return (label, f"{b['median_s']:.2f} s",
            f"min/median/max of {steps} {b['min_s']:.2f}/{b['median_s']:.2f}/{b['max_s']:.2f} s; "
            f"fp32 on the same batches, interleaved: {f['min_s']:.2f}/{f['median_s']:.2f}/"
            f"{f['max_s']:.2f} s ({f['median_s'] / b['median_s']:.1f}×); {goal}{verdict}; "
            f"{OFFICIAL_STEP_S / b['median_s']:.1f}× the official {OFFICIAL_STEP_S} s; 2 threads; "
            f"CPU: {', '.join(bf16_flags())}; bf16 copies of the fp32 weights "
            f"(modeling/model/bf16.py); {_nodes(r['nodes'])}")  # fmt: skip


STEP_TARGETS = {"dense": (1.0, 2.0, 0.25)}
"""Issue #15's targets on the dense profile: seconds a batch-64 step, GB peak RSS, seconds a
batch-16 step."""


def bench_training_step(raw: Path, work: Path, steps: int = 20, profile: str = "demo") -> list[Row]:
    root = ensure_cache(raw, work)
    r = _child(STEP, str(root), str(steps), "fp32", "cpu")
    low = _child(STEP, str(root), str(steps), "fp32", "cpu", "recompute")
    small = _child(STEP, str(root), str(steps), "fp32", "cpu", "batch=16")
    per_scene_loader = None
    try:
        loader = _child(LOADER, str(root), "0", "1024")
        per_scene_loader = loader["rate"]
    except RuntimeError:
        pass
    consumed = 64 / r["median_s"]
    step_target, rss_target, small_target = STEP_TARGETS.get(profile, (None, None, None))
    speed = (f"target ≤ {step_target} s (issue #15)" if step_target else
             f"{OFFICIAL_STEP_S / r['median_s']:.1f}× faster than the official {OFFICIAL_STEP_S} s "
             "(demo profile, the Xeon of the README's first table; target ≥ 5×)")  # fmt: skip
    rss = (
        f"target ≤ {rss_target} GB (issue #15)"
        if rss_target
        else (f"official {OFFICIAL_RSS_GB} GB (target ≤ {OFFICIAL_RSS_GB / 3:.1f} GB)")
    )
    rows: list[Row] = [
        ("training step, batch 64, H=128, full model", f"{r['median_s']:.2f} s",
         f"fwd+bwd+Adam, 2 threads, median of {steps} (middle half {r['p25_s']:.2f}–{r['p75_s']:.2f} s); "
         f"{speed}; first step {r['first_s']:.1f} s; {_nodes(r['nodes'])}"),
        ("peak RSS of that training process", f"{r['rss_mb'] / 1024:.2f} GB",
         f"{rss}; {steps + 2} collated batches held; {_nodes(r['nodes'])}"),
        ("the same step, scene memory recomputed in backward", f"{low['median_s']:.2f} s",
         f"median of {steps} (middle half {low['p25_s']:.2f}–{low['p75_s']:.2f} s); "
         f"`ftgn train --recompute-memory`; same batches, same gradients"),
        ("peak RSS of that training process", f"{low['rss_mb'] / 1024:.2f} GB",
         f"{rss}; {steps + 2} collated batches held"),
        *_floor_rows(r, step_target),
        ("training step, batch 16", f"{small['median_s']:.2f} s",
         f"median of {steps} (middle half {small['p25_s']:.2f}–{small['p75_s']:.2f} s)"
         + (f"; target ≤ {small_target} s (issue #15)" if small_target else "")
         + f"; {_nodes(small['nodes'])}"),
        *[(f"{m} (batch 16)", v, n) for m, v, n in _floor_rows(small, small_target)],
        _bf16_row(root, steps, profile),
        ("parameters", f"{r['params']:,}", "official 1,859,587"),
        ("scenes consumed per second by training", f"{consumed:,.0f}", "64 / step time"),
    ]  # fmt: skip
    if per_scene_loader:
        rows.append(("loader headroom (0 workers)", f"{per_scene_loader / consumed:.0f}×",
                     "target ≥ 10× what a step consumes"))  # fmt: skip
    return rows + bench_gpu_step(root, steps)


def _floor_rows(r: dict, step_target: float | None) -> list[Row]:
    """The step's FLOPs (one batch, counted) over this CPU's matrix-product rate: no kernel or
    schedule makes the step faster than that on these two threads."""
    flops, rate = r.get("flops"), r.get("matmul_flop_s")
    if not flops or not rate:
        return []
    floor = flops["total"] / rate
    linear = flops.get("mm", 0) + flops.get("addmm", 0) + flops.get("bmm", 0)
    verdict = ""
    if step_target and floor > step_target:
        verdict = f"; the {step_target} s target is below it: no fp32 kernel reaches it here"
    elif step_target:
        verdict = f"; the {step_target} s target is above it"
    return [
        ("arithmetic work of one step", f"{flops['total'] / 1e9:,.0f} GFLOP",
         f"fwd+bwd, one batch of N = {r['counted_nodes']}: linear layers {linear / 1e9:,.0f}, "
         f"attention {flops.get('attention', 0) / 1e9:,.0f} (torch.utils.flop_counter; bench/flops.py)"),
        ("float32 matrix product on the step's 2 threads", f"{rate / 1e9:,.0f} GFLOP/s",
         "2048² torch.mm, best of 3 rounds, in the training process"),
        ("arithmetic floor of that step", f"{floor:.2f} s",
         f"work / matmul rate; that batch's timed step {r['counted_step_s']:.2f} s, "
         f"{floor / r['counted_step_s']:.0%} of the product's rate{verdict}"),
    ]  # fmt: skip


def bench_gpu_step(root: Path, steps: int) -> list[Row]:
    """The same step on the first GPU, fp32 and bf16 (bf16 copies of the fp32 weights); nothing
    when there is none."""
    import torch

    if not torch.cuda.is_available():
        return []
    name = torch.cuda.get_device_name(0)
    rows: list[Row] = []
    for precision in ("fp32", "bf16"):
        r = _child(STEP, str(root), str(steps), precision, "cuda")
        rows.append((f"training step on {name}, {precision}", f"{r['median_s'] * 1e3:.0f} ms",
                     f"batch 64, full model, median of {steps}; {OFFICIAL_STEP_S / r['median_s']:.0f}× "
                     f"the official CPU step; {_nodes(r['nodes'])}"))  # fmt: skip
    return rows
