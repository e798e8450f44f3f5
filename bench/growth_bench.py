"""How cost grows with the data (issue #32, part 2): ``ftgn-prep`` over 1k, 10k and 50k dense
scenes, each figure also per scene, printed as one table and written to
``results/growth_dense.json`` (rendered by ``bench.results_tables`` as ``growth-dense``).

Usage: ``python -m bench.growth_bench [--sizes 1000,10000,50000] [--skip 50000:build-w2,...]
[--fresh]``. Raw data (``ftgn-prep synth --profile dense --seed 0``, not timed) and every
figure measured so far are kept under ``.bench/growth/``: a rerun measures only what is missing
(``--fresh``: all again), so an interrupted run resumes. Each command runs as a user runs it, a
subprocess timed by wall clock including its start-up (bytecode cached, parsed maps cached);
the peak RSS of a process is its ``VmHWM``, read from ``/proc`` while it runs.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import shlex
import shutil
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from rich.console import Console
from rich.table import Table

WORK = Path(".bench/growth")
STATE = WORK / "state.json"
RESULTS = Path("results/growth_dense.json")
STEPS = ("start-up", "build-w1", "build-w2", "verify", "index", "index-raw", "loader",
         "view-sample", "view-where")  # fmt: skip
WHERE = "num_agents > 20"
BIN = Path(sys.executable).parent
console = Console()


def load() -> list[float]:
    return [round(x, 2) for x in os.getloadavg()]


def child_env() -> dict[str, str]:
    """As a user's second run: bytecode cached (this machine sets PYTHONDONTWRITEBYTECODE), the
    parsed maps in the benchmarks' map cache (warmed before any timing)."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    env["PYTHONPYCACHEPREFIX"] = str((WORK / "pycache").resolve())
    env.setdefault("FTGN_MAP_CACHE", str(Path(".bench/map-cache").resolve()))
    return env


def _proc_table() -> dict[int, tuple[int, str]]:
    """pid -> (parent pid, command line) of every process."""
    out = {}
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                ppid = int(Path(f"/proc/{d}/stat").read_text().rsplit(")", 1)[1].split()[1])
                cmd = Path(f"/proc/{d}/cmdline").read_bytes().replace(b"\0", b" ").decode()
            except (OSError, IndexError, ValueError):
                continue
            out[int(d)] = (ppid, cmd)
    return out


def _hwm_mb(pid: int) -> float | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024
    except OSError:
        pass
    return None


def timed(cmd: list[str], poll_s: float = 0.2) -> dict[str, Any]:
    """Run ``cmd``; its wall time, output, the load before it, and the peak RSS (MB) of it and
    of each of its spawned worker processes (multiprocessing's resource tracker left out)."""
    before = load()
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            env=child_env())  # fmt: skip
    main_mb: float | None = None
    workers: dict[int, float] = {}
    while proc.poll() is None:
        main_mb = _hwm_mb(proc.pid) or main_mb
        table, mine = _proc_table(), {proc.pid}
        for _ in range(3):  # children, grandchildren
            mine |= {p for p, (pp, _) in table.items() if pp in mine}
        for p in mine - {proc.pid}:
            cmdline = table[p][1]
            if "spawn_main" in cmdline and "resource_tracker" not in cmdline:
                workers[p] = _hwm_mb(p) or workers.get(p, 0.0)
        time.sleep(poll_s)
    wall = time.perf_counter() - t0
    out = proc.stdout.read() if proc.stdout else ""
    if proc.returncode != 0:
        raise RuntimeError(f"{shlex.join(cmd)} failed ({proc.returncode}):\n{out[-3000:]}")
    return {"seconds": round(wall, 3), "load_before": before, "load": load(),
            "main_rss_mb": main_mb, "worker_rss_mb": sorted(workers.values()), "output": out}  # fmt: skip


def prep(*args: str) -> list[str]:
    return [str(BIN / "ftgn-prep"), *args]


def ensure_raw(n: int) -> tuple[Path, float | None]:
    """The raw dense data of ``n`` scenes (generated once; the generation time, or None). synth
    writes nothing into a folder that holds this same synth, whole."""
    raw = WORK / f"raw-{n}"
    if (raw / ".complete").is_file():
        return raw, None
    console.print(f"generating {n:,} dense scenes into {raw} (not timed in the table)")
    cmd = prep("synth", str(raw), "--profile", "dense", "--scenes", str(n), "--seed", "0",
               "--workers", "2")  # fmt: skip
    try:
        r = timed(cmd)
    except RuntimeError:  # an interrupted generation: start it again
        r = timed([*cmd, "--overwrite"])
    (raw / ".complete").touch()
    return raw, r["seconds"]


def warm_maps(raw: Path) -> None:
    """Parse the maps once into the map cache, so that no timed build pays the XML parse."""
    code = ("import sys; from ftgn.pipeline.format_registry import get_format; f = get_format('av1');"
            "m = f.open_maps(f.map_files(sys.argv[1])); [m[c] for c in m]")  # fmt: skip
    subprocess.run(
        [sys.executable, "-c", code, str(raw / "map_files")], check=True, env=child_env()
    )


def build(raw: Path, cache: Path, workers: int) -> dict[str, Any]:
    shutil.rmtree(cache, ignore_errors=True)
    r = timed(prep("build-cache", str(raw), "--maps", str(raw / "map_files"), "--cache", str(cache),
                   "--workers", str(workers)))  # fmt: skip
    stats = json.loads(subprocess.run(prep("stats", "--cache", str(cache), "--json"), check=True,
                                      capture_output=True, text=True, env=child_env()).stdout)  # fmt: skip
    scenes = sum(s["scenes"] for s in stats["splits"].values())
    r["scenes"], r["bytes"] = scenes, sum(s["bytes"] for s in stats["splits"].values())
    r["version"] = stats["version_id"]
    r["own_seconds"] = float(r["output"].rsplit("scenes in ", 1)[1].split(" s", 1)[0])
    return r


def measure(n: int, step: str, raw: Path, cache: Path) -> dict[str, Any]:
    """One figure of one size (the cache: the last build's, kept for the steps after it)."""
    c = str(cache)
    if step == "start-up":
        return timed(prep("--help"))
    if step.startswith("build-w"):
        return build(raw, cache, int(step[-1]))
    if step == "verify":
        return timed(prep("verify", "--cache", c))
    if step in ("index", "index-raw"):  # the index written again from the shards (and hashes)
        (cache / (cache / "LATEST").read_text().strip() / "index.parquet").unlink(missing_ok=True)
        return timed(prep("index", "--cache", c, *(["--raw", str(raw)] if step == "index-raw"
                                                     else [])))  # fmt: skip
    if step == "loader":  # two whole epochs of train, 2 workers, batch 64 (bench.model_bench)
        from bench.model_bench import LOADER, _child

        before = load()
        r = _child(LOADER, c, "2", str(10**9))
        return {"rate": r["rate"], "steady_rate": r["steady_rate"], "load_before": before,
                "load": load(), "worker_rss_mb": r["worker_rss_mb"], "main_rss_mb": r["rss_mb"]}  # fmt: skip
    name, how = (
        ("s10", ["--sample", "0.1"]) if step == "view-sample" else ("busy", ["--where", WHERE])
    )
    shutil.rmtree(cache / name, ignore_errors=True)
    return timed(prep("view", "--cache", c, "--name", name, *how))


def run_size(n: int, state: dict[str, Any], skip: set[str], fresh: bool) -> None:
    raw, gen_s = ensure_raw(n)
    figures = state.setdefault("figures", {}).setdefault(str(n), {})
    if gen_s is not None:
        state.setdefault("synth_s", {})[str(n)] = gen_s  # made it, or found it whole
    warm_maps(raw)
    caches = {w: WORK / f"cache-dense-{n}-w{w}" for w in (1, 2)}
    for step in STEPS:
        if f"{n}:{step}" in skip:
            figures.pop(step, None)
            continue
        kept = [c for c in (caches[2], caches[1]) if (c / "LATEST").is_file()]
        needs_cache = not step.startswith(("build", "start"))
        if step in figures and not fresh and (kept or not needs_cache):
            continue
        if needs_cache and not kept:  # no build kept: make the 1-worker one (measured too)
            figures["build-w1"] = measure(n, "build-w1", raw, caches[1])
            kept = [caches[1]]
        cache = caches[int(step[-1])] if step.startswith("build") else (kept or [caches[1]])[0]
        console.print(f"{n:,} scenes: {step} (load {load()})")
        figures[step] = {k: v for k, v in measure(n, step, raw, cache).items() if k != "output"}
        if step == "build-w2":
            shutil.rmtree(caches[1], ignore_errors=True)
        save(state)
    built = figures.get("build-w2") or figures.get("build-w1")
    if built:
        state.setdefault("dataset_version", {})[str(n)] = built["version"]


def save(state: dict[str, Any]) -> None:
    WORK.mkdir(parents=True, exist_ok=True)
    STATE.write_text(json.dumps(state, indent=1))


def _secs(f: dict[str, Any], n: int) -> tuple[str, float]:
    return f"{f['seconds']:.2f} s · {1000 * f['seconds'] / n:.2f} s/1k", f["seconds"] / n


def _build_row(key: str) -> Any:
    def cell(f: dict[str, Any], n: int) -> tuple[str, float]:
        s = f[key]
        return f"{s:.1f} s · {f['scenes'] / s:,.0f} scenes/s", s / f["scenes"]

    return cell


def _rss(f: dict[str, Any], n: int) -> tuple[str, float]:
    return ", ".join(f"{m:,.0f}" for m in f["worker_rss_mb"]) + " MB", max(f["worker_rss_mb"])


ROWS: list[tuple[str, str, Any]] = [
    ("ftgn-prep start-up (--help), wall", "start-up", lambda f, n: (f"{f['seconds']:.2f} s", f["seconds"])),
    *[row for w in (1, 2) for row in (
        (f"build-cache --workers {w}, wall incl. start-up", f"build-w{w}", _build_row("seconds")),
        (f"  the tool's own count (no start-up), {w} worker(s)", f"build-w{w}", _build_row("own_seconds")),
        (f"  peak RSS of each build worker, {w} worker(s)", f"build-w{w}", _rss))],
    ("bytes per scene", "build-w2", lambda f, n: (f"{f['bytes'] / f['scenes']:,.0f} B", f["bytes"] / f["scenes"])),
    ("verify", "verify", _secs),
    ("index, from the shards", "index", _secs),
    ("index --raw (inputs re-hashed)", "index-raw", _secs),
    ("loader, 2 workers, whole train epoch: 1st / 2nd", "loader",
     lambda f, n: (f"{f['rate']:,.0f} / {f['steady_rate']:,.0f} scenes/s", 1 / f["steady_rate"])),
    ("  peak RSS of each loader worker", "loader", _rss),
    ("view --sample 0.1", "view-sample", _secs),
    (f'view --where "{WHERE}"', "view-where", _secs),
]  # fmt: skip
"""(label, step, cell): cell(figure, scenes) -> (text, cost per scene) (a fixed cost or a peak
RSS: itself); the growth column is the cost at the largest measured size over the smallest's."""


def table_rows(state: dict[str, Any]) -> tuple[list[str], list[list[str]]]:
    """The growth table as text: the header and its rows (also the results block's)."""
    sizes, figures = state["sizes"], state["figures"]
    head = ["figure", *[f"{n:,} scenes" for n in sizes], "per scene, largest ÷ smallest"]
    rows = []
    for label, step, cell in ROWS:
        texts, costs = [], {}
        for n in sizes:
            f = figures.get(str(n), {}).get(step)
            if step == "build-w2" and label.startswith("bytes") and f is None:
                f = figures.get(str(n), {}).get("build-w1")
            if f is None:
                texts.append("not run")
                continue
            text, costs[n] = cell(f, n)
            texts.append(f"{text} (load {f['load'][0]:.1f})")
        lo, hi = min(costs, default=0), max(costs, default=0)
        growth = f"{costs[hi] / costs[lo]:.2f}× ({hi // 1000}k ÷ {lo // 1000}k)" if hi > lo else "—"
        rows.append([label, *texts, growth])
    return head, rows


def show(state: dict[str, Any]) -> None:
    m = state["machine"]
    table = Table(title=f"How cost grows with the data, dense profile ({m['cpu_model']}, "
                  f"{m['cores']} cores; load: the 1-min load average after each figure)",
                  title_justify="left")  # fmt: skip
    head, rows = table_rows(state)
    for i, h in enumerate(head):
        table.add_column(h, justify="left" if i == 0 else "right")
    for row in rows:
        table.add_row(*row)
    console.print(table)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--sizes", default="1000,10000,50000", help="the table's sizes")
    parser.add_argument("--measure", default="", help="sizes to measure now (default: all)")
    parser.add_argument("--skip", default="", help="SIZE:STEP,... not to run (steps: "
                        + ", ".join(STEPS) + ")")  # fmt: skip
    parser.add_argument("--not-run", default="", help="SIZE=why, a size's reason for not run")
    parser.add_argument("--fresh", action="store_true", help="measure again what is kept")
    parser.add_argument("--show", action="store_true", help=f"only print {RESULTS}'s table")
    args = parser.parse_args()
    if args.show:
        return show(json.loads(RESULTS.read_text()))
    from ftgn.modeling.kernel_settings import machine_record

    state: dict[str, Any] = json.loads(STATE.read_text()) if STATE.is_file() else {}
    state["sizes"] = [int(s) for s in args.sizes.split(",")]
    skip = {s for s in args.skip.split(",") if s}
    if args.not_run:
        size, why = args.not_run.split("=", 1)
        state.setdefault("not_run", {})[size] = why
    for n in [int(s) for s in args.measure.split(",") if s] or state["sizes"]:
        run_size(n, state, skip, args.fresh)
        state.get("not_run", {}).pop(str(n), None)
    state.update(command=shlex.join(["python", "-m", "bench.growth_bench", *sys.argv[1:]]),
                 date=datetime.datetime.now().astimezone().isoformat(timespec="seconds"),
                 machine=machine_record(), profile="dense", where=WHERE)  # fmt: skip
    save(state)
    RESULTS.write_text(json.dumps(state, indent=1) + "\n")
    show(state)
    console.print(f"results written to {RESULTS}")


if __name__ == "__main__":
    main()
