"""A training step on a busy machine: steps/s quiet and beside 1 and 2 CPU-bound competitors,
with torch's default OpenMP wait (spin), a passive wait, and ftgn's choice by load at start-up
(``cli/ftgn/openmp.py``).

Each competitor is a single-threaded pure-Python loop. Every figure is printed with the load
average at its end: on a machine shared with other work, "quiet" is only as quiet as that.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

Row = tuple[str, str, str]
OMP_VARS = ("OMP_WAIT_POLICY", "KMP_BLOCKTIME", "GOMP_SPINCOUNT", "OMP_NUM_THREADS")
MODES: dict[str, dict[str, str]] = {
    "spin": {},  # torch's default
    "passive": {"OMP_WAIT_POLICY": "PASSIVE", "KMP_BLOCKTIME": "0"},
    "ftgn": {},  # apply_thread_defaults() in the step process: passive only when busy
}

STEP = """
import json, sys, time
if sys.argv[5] == "ftgn":
    from ftgn.cli.ftgn.openmp import apply_thread_defaults
    apply_thread_defaults()
from functools import partial
import torch
root, batch, steps, threads = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4])
torch.set_num_threads(threads)
from ftgn.modeling.collate import collate
from ftgn.modeling.data import ShardStream, make_loader
from ftgn.modeling.model import ModelConfig, build_model
from ftgn.pipeline.cache.read.split_reader import open_cache
cfg = ModelConfig()
stream = ShardStream(open_cache(root, "train"), seed=0, augment=False)
batches = []
for b in make_loader(stream, batch, 0, collate_fn=partial(collate, config=cfg)):
    batches.append(b)
    if len(batches) == steps + 1: break
torch.manual_seed(0)
model = build_model(cfg)
opt = torch.optim.Adam(model.parameters(), lr=1e-4)
times = []
for b in batches:
    t0 = time.perf_counter()
    loss = model.loss(b, model(b))["total"]
    opt.zero_grad(); loss.backward(); opt.step()
    times.append(time.perf_counter() - t0)
steady = sorted(times[1:])
print(json.dumps({"median_s": steady[len(steady) // 2], "min_s": steady[0], "max_s": steady[-1],
                  "nodes": [int(b.max_nodes) for b in batches[1:]]}))
"""


def _load() -> str:
    return " ".join(Path("/proc/loadavg").read_text().split()[:3])


def step_time(
    root: Path, mode: str, competitors: int, batch: int, steps: int, threads: int
) -> dict:
    """Median step of a fresh process (one of :data:`MODES`) beside ``competitors`` loops."""
    env = {k: v for k, v in os.environ.items() if k not in OMP_VARS} | MODES[mode]
    loops = [
        subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(competitors)
    ]
    try:
        res = subprocess.run(
            [sys.executable, "-c", STEP, str(root), str(batch), str(steps), str(threads), mode],
            capture_output=True, text=True, env=env,
        )  # fmt: skip
    finally:
        for p in loops:
            p.kill()
            p.wait()
    if res.returncode != 0:
        raise RuntimeError(res.stderr[-2000:])
    out: dict = json.loads(res.stdout.strip().splitlines()[-1])
    out["load"] = _load()
    return out


def bench_busy(
    root: Path, batch: int = 64, steps: int = 4, threads: int = 2, echo: bool = False,
    competitors_list: tuple[int, ...] = (0, 1, 2), modes: tuple[str, ...] = tuple(MODES),
) -> list[Row]:  # fmt: skip
    """A row for each wait policy of ``modes`` quiet and beside each count of competitors (0
    is needed: each ratio is to the fastest quiet step). ``echo`` prints each as it is measured
    (a slow machine may not finish: the spin wait beside two competitors is ~20x slower)."""
    rows: list[Row] = []
    results: dict[tuple[str, int], dict] = {}
    if 0 not in competitors_list:
        raise ValueError("the quiet step (0 competitors) is every ratio's reference")
    for competitors in competitors_list:
        for mode in modes:
            r = results[mode, competitors] = step_time(root, mode, competitors, batch, steps,
                                                       threads)  # fmt: skip
            if echo:
                print(f"{mode}, {competitors} competitor(s): median {r['median_s']:.2f} s, "
                      f"load {r['load']}", flush=True)  # fmt: skip
    quiet = min(results[m, 0]["median_s"] for m in modes)
    for mode in modes:
        for competitors in competitors_list:
            r = results[mode, competitors]
            ratio = r["median_s"] / quiet
            target = "; target ≤ 2× the quiet step" if competitors == 1 else ""
            rows.append((
                f"step beside {competitors} competitor(s), {mode}",
                f"{1 / r['median_s']:.2f} steps/s",
                f"batch {batch}, --threads {threads}, median {r['median_s']:.2f} s "
                f"(range {r['min_s']:.2f}–{r['max_s']:.2f}) of {steps}; {ratio:.1f}× the quiet step"
                f"{target}; N = {min(r['nodes'])}–{max(r['nodes'])} nodes; load {r['load']}",
            ))  # fmt: skip
    return rows


if __name__ == "__main__":
    from rich.console import Console
    from rich.table import Table

    # python -m bench.busy_bench CACHE [BATCH STEPS [COMPETITORS [MODES]]], e.g. 64 3 0,1 spin,ftgn
    args = sys.argv[1:]
    table = Table(title=f"busy machine ({args[0]})", title_justify="left")
    for col in ("measurement", "value", "note"):
        table.add_column(col)
    kw: dict = {"batch": int(args[1]), "steps": int(args[2])} if len(args) > 2 else {}
    if len(args) > 3:
        kw["competitors_list"] = tuple(int(c) for c in args[3].split(","))
    if len(args) > 4:
        kw["modes"] = tuple(args[4].split(","))
    for row in bench_busy(Path(args[0]), echo=True, **kw):
        table.add_row(*row)
    Console().print(table)
