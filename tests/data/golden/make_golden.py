"""Regenerate the golden fixtures (see ``tests/golden_lib.py`` and this folder's README).

Run from the repository root: ``.venv/bin/python tests/data/golden/make_golden.py [--inputs]``.
``--inputs`` also rewrites ``inputs.tar.xz`` from ``ftgn-prep synth`` (seed 5, 40 scenes: the 10
densest train files, 2 val, 2 test and both maps); ``--av2-only`` rewrites ``av2_digest.json``
only. Only regenerate when a change of the outputs is intended, and say so in the commit.
"""

from __future__ import annotations

import io
import json
import sys
import tarfile
import tempfile
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # tests/ for golden_lib

from golden_lib import (
    GOLDEN,
    INPUTS_TAR,
    MODEL_CONFIGS,
    array_digest,
    batch_arrays,
    build_av1_scenes,
    build_av2_scene,
    golden_samples,
    model_outputs,
    scene_arrays,
    unpack_inputs,
)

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


def main() -> None:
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
    np.savez_compressed(GOLDEN / "scenes.npz", **arrays)
    samples = golden_samples(scenes)
    batch = batch_arrays(samples, MODEL_CONFIGS["row7"])
    np.savez_compressed(GOLDEN / "batch.npz", **batch)
    model = {
        f"{name}/{k}": v for name in MODEL_CONFIGS for k, v in model_outputs(name, samples).items()
    }
    np.savez_compressed(GOLDEN / "model.npz", **model)
    cpu = {"cpu_capability": torch.backends.cpu.get_cpu_capability()}
    (GOLDEN / "model_cpu.json").write_text(json.dumps(cpu, indent=1) + "\n")
    if SHARED.is_dir():
        write_av2_digest()
    print(f"{len(scenes)} scenes, {len(samples)} samples, {len(MODEL_CONFIGS)} model configs")


if __name__ == "__main__":
    main()
