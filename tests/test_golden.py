"""Golden fixtures: scene building, vectors, collation and every Table 1 row's outputs, losses
and gradients stay what they were when ftgn was checked equal to the official FTGN code
(``tests/golden_lib.py``; regenerate with ``tests/data/golden/make_golden.py`` only when a change
of outputs is intended)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from golden_lib import (
    GOLDEN,
    MODEL_CONFIGS,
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

from ftgn.pipeline.records import LaneMark, LaneType, SceneRecord

POSITION_ATOL_M = 1e-5
"""Scene coordinates: float32 of a float64 computation; a faithful change keeps them to 1e-5 m."""
TRAJECTORY_ATOL_M = 1e-4
"""Model trajectories: the official-equivalence tolerance (1e-4 m of the fp32 reference)."""
GOLDEN_CPU = json.loads((GOLDEN / "model_cpu.json").read_text())["cpu_capability"]
"""The kernel set (``torch.backends.cpu.get_cpu_capability()``) ``model.npz`` was computed with."""
CROSS_CPU_RTOL = 4e-5
"""On another kernel set (AVX2 vs AVX-512) float32 sums round differently, and the official
temporal loop (ten attention steps, no residual) amplifies it: measured on an AVX2 machine against
the AVX-512 fixture, the model arrays differ by at most 1.3e-5 of each array's largest magnitude
(row 2; the no-TG and residual rows by 1e-6). There, each array is held to 4e-5 of its scale."""


def model_tolerance(want: np.ndarray, tight: float) -> float:
    """``tight`` on the fixture's own kernel set, else the cross-CPU bound scaled to ``want``."""
    if torch.backends.cpu.get_cpu_capability() == GOLDEN_CPU:
        return tight
    return max(tight, CROSS_CPU_RTOL * float(np.abs(want).max()))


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


@pytest.mark.parametrize("name", list(MODEL_CONFIGS))
def test_model_outputs_losses_and_gradients(name: str, scenes: list[SceneRecord]) -> None:
    want = {
        k.split("/", 1)[1]: v
        for k, v in np.load(GOLDEN / "model.npz").items()
        if k.startswith(f"{name}/")
    }
    got = model_outputs(name, golden_samples(scenes))
    assert str(got["grad_names"]) == str(want["grad_names"]), "parameter names changed"
    for key in ("trajectories", "train_trajectories", "goals"):
        _compare(
            f"{name} {key}", got[key], want[key], model_tolerance(want[key], TRAJECTORY_ATOL_M)
        )
    logit_atol = model_tolerance(want["logits"], 1e-4)
    np.testing.assert_allclose(got["logits"], want["logits"], rtol=1e-4, atol=logit_atol)
    # a probability moves at most as much as the logits do
    prob_atol = model_tolerance(want["logits"], 1e-5)
    np.testing.assert_allclose(got["probabilities"], want["probabilities"], rtol=0, atol=prob_atol)
    np.testing.assert_allclose(got["losses"], want["losses"], rtol=1e-5, atol=1e-6)
    grad_atol = model_tolerance(want["grad_norms"], 1e-6)
    np.testing.assert_allclose(got["grad_norms"], want["grad_norms"], rtol=1e-3, atol=grad_atol)


@pytest.mark.parametrize("name", ["row1", "row7", "row7-residual"])
def test_batch_of_one_equals_golden(name: str, scenes: list[SceneRecord]) -> None:
    """Canonical padding: each scene alone gives the golden batched trajectories."""
    want = np.load(GOLDEN / "model.npz")[f"{name}/trajectories"]
    atol = model_tolerance(want, TRAJECTORY_ATOL_M)
    for b, traj in enumerate(single_scene_trajectories(name, golden_samples(scenes))):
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
