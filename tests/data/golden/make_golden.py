"""Regenerate the golden fixtures (see ``tests/golden_lib.py`` and this folder's README).

Run from the repository root: ``.venv/bin/python tests/data/golden/make_golden.py [--inputs]``.
``--inputs`` also rewrites ``inputs.tar.xz`` from ``ftgn-prep synth`` (seed 5, 40 scenes: the 10
densest train files, 2 val, 2 test and both maps); ``--av2-only`` rewrites ``av2_digest.json``
only; ``--float64`` rewrites only the float64 reference ``model64.npz`` and the float32 budgets
``model_budget.json`` (measured in a child process under every kernel setting of this machine). Only regenerate when a change of the outputs is
intended, and say so in the commit.
"""

from __future__ import annotations

import io
import json
import os
import platform
import subprocess
import sys
import tarfile
import tempfile
from pathlib import Path
from typing import Any, cast

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # tests/ for golden_lib

from golden_lib import (
    BUDGET_FACTOR,
    GOLDEN,
    INPUTS_TAR,
    MODEL_CONFIGS,
    RELATIVE_KEYS,
    array_digest,
    batch_arrays,
    build_av1_scenes,
    build_av2_scene,
    float_outputs,
    golden_samples,
    model_outputs,
    scene_arrays,
    unpack_inputs,
)

from ftgn.modeling.collate import Sample
from ftgn.modeling.kernel_settings import kernel_settings, setting_environ

SHARED = Path(__file__).resolve().parents[4] / "shared" / "data"


def write_inputs() -> None:
    from ftgn.pipeline.av1.synth import SynthConfig, write_dataset

    with tempfile.TemporaryDirectory() as tmp:
        raw = Path(tmp) / "raw"
        write_dataset(raw, SynthConfig(scenes=40, seed=5))
        pick = {
            "train": sorted((raw / "train/data").glob("*.csv"), key=lambda p: -p.stat().st_size)[
                :10
            ],
            "val": sorted((raw / "val/data").glob("*.csv"))[:2],
            "test_obs": sorted((raw / "test_obs/data").glob("*.csv"))[:2],
        }
        buf = io.BytesIO()
        with tarfile.open(fileobj=buf, mode="w:xz", preset=9) as tar:
            files = sorted((raw / "map_files").glob("*.xml"))
            files += sorted(p for v in pick.values() for p in v)
            for f in files:
                info = tar.gettarinfo(f, arcname=f"av1/{f.relative_to(raw).as_posix()}")
                info.mtime, info.uid, info.gid, info.uname, info.gname = 0, 0, 0, "", ""
                with open(f, "rb") as fh:
                    tar.addfile(info, fh)
        INPUTS_TAR.write_bytes(buf.getvalue())


def write_av2_digest() -> None:
    av2 = build_av2_scene(SHARED)
    digest = {k: array_digest(v) for k, v in scene_arrays(av2).items()}
    (GOLDEN / "av2_digest.json").write_text(json.dumps(digest, indent=1, sort_keys=True) + "\n")


def golden_scenes_samples() -> list[Sample]:
    with tempfile.TemporaryDirectory() as tmp:
        return golden_samples(build_av1_scenes(unpack_inputs(Path(tmp))))


def dump_float32(path: Path) -> None:
    """This process's float32 outputs (run in a child under one kernel setting)."""
    # Any: mypy checks the values of a ** dict against np.savez's allow_pickle (a bool) too.
    np.savez(path, **cast(dict[str, Any], float_outputs(golden_scenes_samples(), torch.float32)))


def cpu_model() -> str:
    """``model name`` of /proc/cpuinfo and the CPU's AVX-512 / AMX flags, as lscpu shows them."""
    text = Path("/proc/cpuinfo").read_text() if Path("/proc/cpuinfo").exists() else ""
    lines = text.splitlines()
    name = next((ln.split(":", 1)[1].strip() for ln in lines if ln.startswith("model name")), "")
    flags = next((ln.split(":", 1)[1].split() for ln in lines if ln.startswith("flags")), [])
    wide = sorted(f for f in flags if f.startswith(("avx512", "amx")) or f == "avx2")
    return f"{name or 'unknown'} ({' '.join(wide)})"


def write_float64() -> None:
    """``model64.npz`` (the float64 reference) and ``model_budget.json``: for each array,
    :data:`BUDGET_FACTOR` times the largest float32-vs-float64 deviation measured here under
    every kernel setting (absolute, and per element for :data:`RELATIVE_KEYS`). The committed
    float32 fixture, another CPU kind's, stays out: its own test checks it against these."""
    reference = float_outputs(golden_scenes_samples(), torch.float64)
    np.savez_compressed(GOLDEN / "model64.npz", **cast(dict[str, Any], reference))
    runs: dict[str, dict[str, np.ndarray]] = {}  # the committed model.npz stays out: its test
    script = Path(__file__).resolve()
    with tempfile.TemporaryDirectory() as tmp:
        for setting in kernel_settings():
            out = Path(tmp) / f"{len(runs)}.npz"
            env = setting_environ(setting, dict(os.environ))
            subprocess.run([sys.executable, str(script), "--dump-float32", str(out)], env=env,
                           check=True)  # fmt: skip
            runs[setting.name] = dict(np.load(out))
    deviation = {
        k: {name: float(np.abs(r[k].astype(np.float64) - ref).max()) for name, r in runs.items()}
        for k, ref in reference.items()
    }
    relative = {
        k: {name: float(np.max(np.abs(r[k].astype(np.float64) - ref) / np.maximum(np.abs(ref),
                                                                                   1e-12)))
            for name, r in runs.items()}
        for k, ref in reference.items() if k.endswith(RELATIVE_KEYS)
    }  # fmt: skip
    budget = {
        "factor": BUDGET_FACTOR,
        "relative_budget": {k: BUDGET_FACTOR * max(d.values()) for k, d in relative.items()},
        "measured_on": platform.processor() or platform.machine(),
        "cpu_model": cpu_model(),
        "runs": list(runs),
        "budget": {k: BUDGET_FACTOR * max(d.values()) for k, d in deviation.items()},
        "deviation": deviation,
    }
    (GOLDEN / "model_budget.json").write_text(json.dumps(budget, indent=1, sort_keys=True) + "\n")


def main() -> None:
    if "--dump-float32" in sys.argv:
        dump_float32(Path(sys.argv[sys.argv.index("--dump-float32") + 1]))
        return
    if "--float64" in sys.argv:
        write_float64()
        return
    if "--av2-only" in sys.argv:
        write_av2_digest()
        return
    if "--inputs" in sys.argv:
        write_inputs()
    with tempfile.TemporaryDirectory() as tmp:
        raw = unpack_inputs(Path(tmp))
        scenes = build_av1_scenes(raw)
    arrays = {
        f"{i:02d}/{k}": v
        for i, s in enumerate(scenes)
        for k, v in scene_arrays(s, lane_labels=False).items()
    }
    np.savez_compressed(GOLDEN / "scenes.npz", **cast(dict[str, Any], arrays))
    samples = golden_samples(scenes)
    batch = batch_arrays(samples, MODEL_CONFIGS["row7"])
    np.savez_compressed(GOLDEN / "batch.npz", **cast(dict[str, Any], batch))
    model = {
        f"{name}/{k}": v for name in MODEL_CONFIGS for k, v in model_outputs(name, samples).items()
    }
    np.savez_compressed(GOLDEN / "model.npz", **cast(dict[str, Any], model))
    write_float64()
    if SHARED.is_dir():
        write_av2_digest()
    print(f"{len(scenes)} scenes, {len(samples)} samples, {len(MODEL_CONFIGS)} model configs")


if __name__ == "__main__":
    main()
