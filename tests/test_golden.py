"""Golden fixtures: scene building, vectors, collation and every Table 1 row's outputs, losses
and gradients stay what they were when ftgn was checked equal to the official FTGN code
(``tests/golden_lib.py``; regenerate with ``tests/data/golden/make_golden.py`` only when a change
of outputs is intended)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from golden_lib import (
    FLOAT32_RTOL,
    FLOAT64_RTOL,
    GOLDEN,
    MODEL_CONFIGS,
    RELATIVE_KEYS,
    array_digest,
    batch_arrays,
    build_av1_scenes,
    build_av2_scene,
    golden_samples,
    model_outputs,
    scene_arrays,
    single_scene_trajectories,
    unpack_inputs,
)

from ftgn.modeling.kernel_settings import KernelSetting, kernel_settings, setting_environ
from ftgn.pipeline.records import LaneMark, LaneType, SceneRecord

POSITION_ATOL_M = 1e-5
"""Scene coordinates: float32 of a float64 computation; a faithful change keeps them to 1e-5 m."""
MODEL64 = dict(np.load(GOLDEN / "model64.npz"))
"""The float64 reference (``golden_lib``): what the model computes, on any CPU kind."""
_BUDGETS = json.loads((GOLDEN / "model_budget.json").read_text())
BUDGET = _BUDGETS["budget"]
"""How far float32 may lie from :data:`MODEL64`, per array (measured; see ``golden_lib``)."""
RELATIVE_BUDGET = _BUDGETS["relative_budget"]
"""The same per element, relative to each value, for :data:`RELATIVE_KEYS`."""


def float32_budget(key: str) -> float:
    """The measured budget of ``key`` (``row/array``), at least :data:`FLOAT32_RTOL` of its
    scale."""
    scale = float(np.abs(MODEL64[key]).max())
    return max(BUDGET[key], FLOAT32_RTOL * scale)


def check_against_float64(name: str, got: dict[str, np.ndarray], dtype: torch.dtype) -> None:
    """Every float array of ``got`` (config ``name``) against the float64 reference: to
    :data:`FLOAT64_RTOL` of its scale in float64, within its measured budget in float32."""
    for key, value in got.items():
        if key == "grad_names":
            continue
        want = MODEL64[f"{name}/{key}"]
        assert value.shape == want.shape, f"{name} {key}: shape {value.shape}, golden {want.shape}"
        scale = float(np.abs(want).max())
        if dtype == torch.float64:
            rtol, atol = 0.0, FLOAT64_RTOL * scale
        elif key in RELATIVE_KEYS:  # each value to its own measured relative budget
            rtol, atol = max(RELATIVE_BUDGET[f"{name}/{key}"], FLOAT32_RTOL), 1e-7 * scale
        else:
            rtol, atol = 0.0, float32_budget(f"{name}/{key}")
        np.testing.assert_allclose(value, want, rtol=rtol, atol=atol, err_msg=f"{name} {key}")


@pytest.fixture(scope="module")
def scenes(tmp_path_factory: pytest.TempPathFactory) -> list[SceneRecord]:
    return build_av1_scenes(unpack_inputs(tmp_path_factory.mktemp("golden")))


@pytest.fixture(scope="module")
def golden_scenes() -> dict[str, np.ndarray]:
    return dict(np.load(GOLDEN / "scenes.npz"))


def _compare(name: str, got: np.ndarray, want: np.ndarray, atol: float) -> None:
    assert got.shape == want.shape, f"{name}: shape {got.shape}, golden {want.shape}"
    assert got.dtype == want.dtype, f"{name}: dtype {got.dtype}, golden {want.dtype}"
    if want.dtype.kind == "f":
        np.testing.assert_allclose(got, want, rtol=0, atol=atol, err_msg=name)
    else:
        np.testing.assert_array_equal(got, want, err_msg=name)


def test_scene_records_and_vectors(
    scenes: list[SceneRecord], golden_scenes: dict[str, np.ndarray]
) -> None:
    count = len({k.split("/")[0] for k in golden_scenes})
    assert len(scenes) == count == 17
    for i, scene in enumerate(scenes):
        got = scene_arrays(scene, lane_labels=False)
        # Added with shard schema v2: Argoverse 1 lanes are VEHICLE with UNKNOWN marks.
        assert all((v == w).all() for v, w in zip(
            scene.lane_labels(), (LaneType.VEHICLE, LaneMark.UNKNOWN, LaneMark.UNKNOWN),
            strict=True,
        )), f"scene {i}: AV1 lane labels"  # fmt: skip
        want = {
            k.split("/", 1)[1]: v for k, v in golden_scenes.items() if k.startswith(f"{i:02d}/")
        }
        assert sorted(got) == sorted(want), f"scene {i}: fields differ"
        for key, value in want.items():
            atol = (
                0.0
                if key in ("origin_city_xy", "rotation_rad", "start_timestamp_s")
                else POSITION_ATOL_M
            )
            _compare(f"scene {i} {key}", np.asarray(got[key]), value, atol)


@pytest.mark.parametrize("deferred", [False, True], ids=["per-scene", "batched"])
def test_collated_batch(scenes: list[SceneRecord], deferred: bool) -> None:
    """Either way of making the vectors (per scene, or by collate for the batch: what the
    stream's samples take) gives the frozen batch."""
    want = dict(np.load(GOLDEN / "batch.npz"))
    got = batch_arrays(golden_samples(scenes, deferred=deferred), MODEL_CONFIGS["row7"])
    assert sorted(got) == sorted(want)
    for key, value in want.items():
        _compare(f"batch {key}", got[key], value, POSITION_ATOL_M)


DTYPES = pytest.mark.parametrize("dtype", [torch.float64, torch.float32], ids=["fp64", "fp32"])


@DTYPES
@pytest.mark.parametrize("name", list(MODEL_CONFIGS))
def test_model_outputs_losses_and_gradients(
    name: str, dtype: torch.dtype, scenes: list[SceneRecord]
) -> None:
    """Outputs, losses and gradient norms equal the float64 reference: tightly in float64 (the
    math, on any CPU), within the measured float32 budget in float32 (the fast path)."""
    got = model_outputs(name, golden_samples(scenes), dtype)
    want_names = str(np.load(GOLDEN / "model.npz")[f"{name}/grad_names"])
    assert str(got["grad_names"]) == want_names, "parameter names changed"
    assert got["trajectories"].dtype == np.dtype(str(dtype).removeprefix("torch."))
    check_against_float64(name, got, dtype)


@pytest.mark.parametrize("name", list(MODEL_CONFIGS))
def test_float32_fixture_is_the_float64_model(name: str) -> None:
    """``model.npz``, the float32 outputs checked equal to the official model's, computed on
    another CPU kind (a Sapphire Rapids Xeon) than the budgets were measured on, lies within
    them: the two fixtures are one model, and the budgets hold across CPU kinds."""
    fixture = np.load(GOLDEN / "model.npz")
    got = {k.split("/", 1)[1]: fixture[k] for k in fixture.files if k.startswith(f"{name}/")}
    got["single"] = got["trajectories"]
    check_against_float64(name, got, torch.float32)


@DTYPES
@pytest.mark.parametrize("name", ["row1", "row7", "row7-residual"])
def test_batch_of_one_equals_golden(
    name: str, dtype: torch.dtype, scenes: list[SceneRecord]
) -> None:
    """Canonical padding: each scene alone gives the golden batched trajectories."""
    want = MODEL64[f"{name}/trajectories"]
    scale = float(np.abs(want).max())
    atol = FLOAT64_RTOL * scale if dtype == torch.float64 else float32_budget(f"{name}/single")
    got = single_scene_trajectories(name, golden_samples(scenes), dtype)
    for b, traj in enumerate(got):
        np.testing.assert_allclose(traj, want[b], rtol=0, atol=atol, err_msg=f"scene {b}")


def test_av2_scene_digest(shared_data: Path) -> None:
    want = json.loads((GOLDEN / "av2_digest.json").read_text())
    got = {k: array_digest(v) for k, v in scene_arrays(build_av2_scene(shared_data)).items()}
    assert sorted(got) == sorted(want)
    for key, w in want.items():
        g = got[key]
        assert (g["dtype"], g["shape"]) == (w["dtype"], w["shape"]), key
        if "sha256" in w:
            assert g["sha256"] == w["sha256"], key
        else:
            for m in ("sum", "abs_sum", "sq_sum", "weighted"):
                assert g[m] == pytest.approx(w[m], rel=1e-6, abs=1e-3), f"{key} {m}"


@pytest.mark.slow  # the file again in a child process per setting (~15 s each)
@pytest.mark.parametrize("setting", kernel_settings()[1:], ids=lambda s: s.name)
def test_golden_under_every_kernel_setting(setting: KernelSetting) -> None:
    """Every golden check above passes under each kernel setting this machine offers: as on a CPU
    kind whose torch, MKL, oneDNN or NumPy kernels sum in another order."""
    env = setting_environ(setting, dict(os.environ))
    if "ATEN_CPU_CAPABILITY" in setting.env:  # the setting reaches the child's torch
        probe = "import torch; print(torch.backends.cpu.get_cpu_capability())"
        got = subprocess.run([sys.executable, "-c", probe], env=env, capture_output=True,
                             text=True, check=True).stdout.strip()  # fmt: skip
        assert got.lower() == setting.env["ATEN_CPU_CAPABILITY"], got
    res = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-m", "not slow",
         str(Path(__file__))],
        env=env, capture_output=True, text=True, cwd=Path(__file__).parents[1],
    )  # fmt: skip
    assert res.returncode == 0, f"{setting.name} {setting.env}:\n{res.stdout[-3000:]}{res.stderr}"
    assert " passed" in res.stdout and "failed" not in res.stdout, res.stdout[-500:]
