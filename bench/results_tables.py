"""The README's measured tables, rendered from the results files that hold them.

A README block between ``<!-- results: NAME -->`` and ``<!-- /results -->`` is :func:`render`
of ``NAME``, made from a JSON file in ``results/`` that the measuring command wrote
(``make bench-kernels``, ``make table1``, ...). ``python -m bench.results_tables`` rewrites every
block of README.md from the files; ``tests/test_results_tables.py`` fails when a block and its file
disagree, so a figure cannot go stale without the test saying so.
"""

from __future__ import annotations

import json
import re
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "results"
SHOWN = ("minADE", "minFDE", "MR", "brier-minFDE")
HEAD = "| " + " | ".join(f"{k}₆" for k in SHOWN) + " |"
BLOCK = re.compile(r"(<!-- results: ([\w-]+) -->\n)(.*?)(<!-- /results -->)", re.S)
PAPER_COMPONENTS = {1: "no temporal graph (VectorNet)", 7: "full FTGN, the paper's temporal loop"}


_LOADED: list[tuple[str, dict[str, Any]]] = []
"""The results files the block being rendered has read, for its provenance line."""


def load(name: str) -> dict[str, Any]:
    data: dict[str, Any] = json.loads((RESULTS / name).read_text())
    _LOADED.append((name, data))
    return data


def provenance(name: str, data: dict[str, Any]) -> str:
    """Which code made a file's figures, as the file records it: a figure of older code says
    so by itself (a reader compares the commit with the checkout's)."""
    code = data.get("machine", {}).get("code")
    if not code:
        return (f"`results/{name}` records no commit (it predates commit records): its code is "
                "that of the commit that last wrote the file.")  # fmt: skip
    commit = code.get("commit") or "outside git"
    return (f"`results/{name}`: ftgn {code['ftgn']}, commit `{commit}`, dataset code version "
            f"`{code['dataset_code_version']}`.")  # fmt: skip


def machine_line(machine: dict[str, Any]) -> str:
    flags = " ".join(machine.get("cpu_flags", []))
    return (f"{machine['cpu_model']}, {machine['cores']} cores ({flags}; torch kernel set "
            f"{machine['torch_cpu_capability']})")  # fmt: skip


def demo_table() -> str:
    """``make demo``'s printed table, from the default setting of ``demo_kernels.json``."""
    data = load("demo_kernels.json")
    table = data["settings"]["default"]["table"]
    lines = ["| model " + HEAD, "|---" * (len(SHOWN) + 1) + "|"]
    for model, cells in table.items():
        lines.append(f"| {model} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def demo_kernels() -> str:
    """The demo's table under each kernel setting, and whether the shards matched."""
    data = load("demo_kernels.json")
    lines = [f"Measured by `make bench-kernels` on {machine_line(data['machine'])}, dataset "
             f"version `{data['dataset_version']}`:", "",
             "| setting | environment | " + " | ".join(f"FTGN {k}₆" for k in SHOWN) + " |",
             "|---" * (len(SHOWN) + 2) + "|"]  # fmt: skip
    for name, r in data["settings"].items():
        env = " ".join(f"`{k}={v}`" for k, v in r["env"].items()) or "—"
        if name.startswith("cache="):
            env = "default kernels, trained on the cache rebuilt with every kernel lowered"
        lines.append(f"| {name} | {env} | " + " | ".join(r["table"]["FTGN"]) + " |")
    lines.append("")
    same = "identical" if data["identical_tables"] else "**not identical**"
    lines.append(f"The printed tables are {same} under all {len(data['settings'])} settings.")
    if "cache" in data:
        c = data["cache"]
        if data.get("identical_shards"):
            lines.append(f"The cache rebuilt under `{c['setting']}` has the same bytes in every "
                         "shard.")  # fmt: skip
        else:
            diff = c.get("differences")
            if not diff:
                lines.append(f"The cache rebuilt under `{c['setting']}` (the same version id) is "
                             "not byte-identical; this file does not record which arrays differ "
                             "(`make bench-kernels` with `--train-on-rebuilt` does).")  # fmt: skip
                return "\n".join(lines) + "\n"
            arrays = ", ".join(f"`{a}` ({n} shards)" for a, n in
                               diff.get("shards_per_array", {}).items())  # fmt: skip
            fields = "; ".join(f"`{f}` in {d['scenes']} scenes by at most {d['max_abs']:.1e}"
                               for f, d in diff.get("scenes_per_field", {}).items())  # fmt: skip
            lines.append(f"The cache rebuilt under `{c['setting']}` (the same version id) is not "
                         f"byte-identical: only {arrays} differ ({fields}): NumPy's AVX-512 and "
                         "AVX2 float64 trigonometry differ in the last bit.")  # fmt: skip
    return "\n".join(lines) + "\n"


def demo_cost() -> str:
    """A demo training step in fp32 and in fp64 (``--cost-steps`` of ``make bench-kernels``)."""
    data = load("demo_kernels.json")
    c = data["cost"]
    lines = ["| precision | median step (s), each pair |", "|---|---|"]
    for p in ("fp32", "fp64"):
        lines.append(f"| {p} | " + ", ".join(f"{v:.3f}" for v in c[f"{p}_s"]) + " |")
    lines += ["", f"fp64 / fp32: {', '.join(f'{r:.2f}' for r in c['ratio'])} (steps 6 to "
                  f"{c['steps']} of each run, {c['pairs']} pairs, on {machine_line(data['machine'])})."]  # fmt: skip
    return "\n".join(lines) + "\n"


def _mean_sd(m: dict[str, float]) -> str:
    return f"{m['mean']:.3f} ± {m['sd']:.3f}" if m["seeds"] > 1 else f"{m['mean']:.3f}"


def _interval(d: dict[str, float]) -> str:
    sure = d["low"] > 0 or d["high"] < 0
    text = f"{d['difference']:+.3f} [{d['low']:+.3f}, {d['high']:+.3f}]"
    return f"**{text}**" if sure else text


def table1(file: str, *, means: bool = True) -> Callable[[], str]:
    """Table 1 of ``ftgn ablate --seeds`` (a results file): mean ± sd over seeds, then each
    row's difference from the reference with its paired bootstrap 95% interval (``means``
    False: the differences only, for a second reference over the same runs)."""

    def render() -> str:
        data = load(file)
        ref = data["reference"]
        recipe = data["model"][ref]["train_config"]
        model = data["model"][ref]["model_config"]
        if not means:
            return "\n".join(["`" + data["command"] + "`:", "", *differences(data, ref)]) + "\n"
        lines = [
            f"`{data['command']}`, {data['date'][:10]}, on {machine_line(data['machine'])}; "
            f"dataset version `{data['dataset_version'][:16]}`, {data['scenes']} val scenes, "
            f"{data['seeds']} seeds per row (seeds {recipe['seed']}.."
            f"{recipe['seed'] + data['seeds'] - 1}), width {model['hidden']}, "
            f"{data['model'][ref]['steps']} steps of batch {recipe['batch_size']}, lr "
            f"{recipe['lr']:g}, {recipe['precision']}. Mean ± sd over seeds:",
            "",
            "| row | " + HEAD.removeprefix("| "),
            "|---" * (len(SHOWN) + 1) + "|",
        ]
        cv = data["constant velocity"]
        lines.append("| constant velocity (K = 1) | "
                     + " | ".join(f"{cv[k]:.3f}" if k in cv else "—" for k in SHOWN) + " |")  # fmt: skip
        for name, r in data["rows"].items():
            lines.append(f"| {name} | " + " | ".join(_mean_sd(r["metrics"][k]) for k in SHOWN)
                         + " |")  # fmt: skip
        lines += ["", *differences(data, ref)]
        return "\n".join(lines) + "\n"

    return render


def differences(data: dict[str, Any], ref: str) -> list[str]:
    """Each row's difference from ``ref`` with its interval, as table lines."""
    lines = [f"Difference from row {ref} (negative: better) and its paired bootstrap 95% "
             f"interval over scenes and seeds ({data['resamples']} resamples; bold: the "
             "interval excludes 0):", "",
             "| row | " + " | ".join(f"Δ {k}₆" for k in SHOWN) + " |",
             "|---" * (len(SHOWN) + 1) + "|"]  # fmt: skip
    for name, r in data["rows"].items():
        if "vs_reference" in r:
            lines.append(f"| {name} | "
                         + " | ".join(_interval(r["vs_reference"][k]) for k in SHOWN) + " |")  # fmt: skip
    return lines


def growth_dense() -> str:
    """``python -m bench.growth_bench``'s table: each figure at each size, per scene, and how the
    per-scene cost moved from the smallest measured size to the largest."""
    import importlib.util  # by path: the tests load this file outside the bench package

    spec = importlib.util.spec_from_file_location(
        "growth_bench", ROOT / "bench" / "growth_bench.py"
    )
    assert spec is not None and spec.loader is not None
    growth = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(growth)
    data = load("growth_dense.json")
    head, rows = growth.table_rows(data)
    versions = ", ".join(f"{int(n):,}: `{v[:16]}`" for n, v in data["dataset_version"].items())
    lines = [f"`{data['command']}`, {data['date'][:10]}, on {machine_line(data['machine'])}; "
             f"profile {data['profile']}, dataset versions {versions}. Every figure is the wall "
             "time of the `ftgn-prep` command (start-up included) or the rate it gives, with the "
             "1-minute load average after it; RSS rows: peak (VmHWM) of each worker process, "
             "their growth column the ratio of the peaks.", "",
             "| " + " | ".join(head) + " |", "|---" * len(head) + "|"]  # fmt: skip
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    notes = [f"{int(n):,} scenes: {why}" for n, why in data.get("not_run", {}).items()]
    return "\n".join(lines + (["", *notes] if notes else [])) + "\n"


def bf16_accuracy() -> str:
    """``python -m bench.bf16_accuracy``: fp32 and bf16 trained for the same steps and seeds, their
    training curves (mean over seeds) and scores, and bf16's paired interval against fp32."""
    data = load("bf16_accuracy.json")
    d, cfg, runs = data["data"], data["model_config"], data["runs"]
    lines = [f"`{data['command']}`, {data['date'][:10]}, on {machine_line(data['machine'])}; "
             f"profile {d['profile']}, dataset version `{data['dataset_version'][:16]}`, "
             f"{d['train_scenes']} train and {d['val_scenes']} val scenes, {data['seeds']} seeds "
             f"per precision (seeds 0..{data['seeds'] - 1}), width {cfg['hidden']}, "
             f"{data['steps']} steps of batch {data['batch_size']}, lr {data['lr']:g}, "
             f"{data['threads']} thread a run. Mean ± sd over seeds:", "",
             "| precision | " + HEAD.removeprefix("| "), "|---" * (len(SHOWN) + 1) + "|"]  # fmt: skip
    for precision in ("fp32", "bf16"):
        m = data["metrics"][precision]["metrics"]
        lines.append(f"| {precision} | " + " | ".join(_mean_sd(m[k]) for k in SHOWN) + " |")
    every = runs["fp32"][0]["curve"]["every"]
    n = min(len(r["curve"]["loss_total"]) for p in runs.values() for r in p)
    marks = sorted({max(0, n // 4 * q - 1) for q in (1, 2, 3, 4)} | {0})
    lines += ["", f"Training loss, mean of {every} steps, mean over seeds:", "",
              "| precision | " + " | ".join(f"steps {i * every + 1}–{(i + 1) * every}"
                                          for i in marks) + " |",
              "|---" * (len(marks) + 1) + "|"]  # fmt: skip
    for precision in ("fp32", "bf16"):
        curves = [r["curve"]["loss_total"] for r in runs[precision]]
        lines.append(f"| {precision} | " + " | ".join(
            f"{sum(c[i] for c in curves) / len(curves):.3f}" for i in marks) + " |")  # fmt: skip
    diff = data["metrics"]["bf16"]["vs_reference"]
    lines += ["", "bf16 − fp32 (negative: bf16 better) and its paired bootstrap 95% interval "
              f"over scenes and seeds ({data['resamples']} resamples; bold: the interval "
              "excludes 0):", "", "| " + " | ".join(f"Δ {k}₆" for k in SHOWN) + " |",
              "|---" * len(SHOWN) + "|", "| " + " | ".join(_interval(diff[k]) for k in SHOWN)
              + " |"]  # fmt: skip
    return "\n".join(lines) + "\n"


def bf16_step() -> str:
    """``python -m bench.bf16_step``: the bf16 and the fp32 training step on the same batches,
    interleaved, next to issue #32's target and the official step."""
    data = load("bf16_step.json")
    spread, target, official = data["spread"], data["target_s"], data["official_step_s"]
    nodes = sorted(data["nodes"])
    lines = [f"`{data['command']}`, {data['date'][:10]}, on {machine_line(data['machine'])}; "
             f"profile {data['profile']}, dataset version `{data['dataset_version'][:16]}`; "
             f"the full model (width {data['hidden']}), batch {data['batch_size']}, "
             f"{data['threads']} threads, forward + backward + Adam; {data['steps']} steps of "
             f"each precision after 2 untimed, N = {nodes[0]}–{nodes[-1]} nodes per batch:", "",
             "| precision | min (s) | median (s) | max (s) | vs official step |",
             "|---|---|---|---|---|"]  # fmt: skip
    for p in ("fp32", "bf16"):
        t = spread[p]
        lines.append(f"| {p} | {t['min_s']:.2f} | {t['median_s']:.2f} | {t['max_s']:.2f} | "
                     f"{official / t['median_s']:.1f}× |")  # fmt: skip
    b, f = spread["bf16"]["median_s"], spread["fp32"]["median_s"]
    verdict = "met" if b <= target else "not met"
    lines += ["", f"bf16 / fp32 median: {b / f:.2f}. Target ≤ {target} s (issue #32): {verdict}. "
              f"Official step: {official} s (`OFFICIAL_STEP_S` of bench/model_bench.py: the "
              "official code, batch 64, on this CPU kind, issue #32)."]  # fmt: skip
    return "\n".join(lines) + "\n"


BLOCKS: dict[str, Callable[[], str]] = {
    "demo-table": demo_table,
    "demo-kernels": demo_kernels,
    "demo-cost": demo_cost,
    "table1-demo": table1("table1_demo.json"),
    "table1-dense": table1("table1_dense.json"),
    "table1-demo-ref7": table1("table1_demo_ref7.json", means=False),
    "growth-dense": growth_dense,
    "bf16-accuracy": bf16_accuracy,
    "bf16-step": bf16_step,
}


def render(name: str) -> str:
    """Block ``name``, ending with the provenance of every results file it read."""
    if name not in BLOCKS:
        raise KeyError(f"no results block {name!r}; known: {', '.join(BLOCKS)}")
    _LOADED.clear()
    body = BLOCKS[name]()
    seen = dict(_LOADED)
    return body + "\n" + "\n".join(provenance(n, d) for n, d in seen.items()) + "\n"


def blocks(text: str) -> list[tuple[str, str]]:
    """(name, content) of every results block of a document."""
    return [(m.group(2), m.group(3)) for m in BLOCK.finditer(text)]


def rewrite(text: str) -> str:
    return BLOCK.sub(lambda m: m.group(1) + render(m.group(2)) + m.group(4), text)


def main() -> None:
    pages = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
    for path in [Path(p) for p in sys.argv[1:]] or pages:
        path.write_text(rewrite(path.read_text()))
        print(f"rewrote the results blocks of {path}")


if __name__ == "__main__":
    main()
