"""Golden fixtures: today's scene building and model outputs, frozen (shared by the generator
``tests/data/golden/make_golden.py`` and ``tests/test_golden.py``).

ftgn's model inputs were checked equal to the official FTGN preprocessing, and its forward pass
equal to the official model; these fixtures keep that true through refactors and optimizations:

- ``scenes.npz``: every field of the :class:`SceneRecord` and its vectors for the committed inputs
  (``tests/data/av1_tiny`` and the synthetic Argoverse 1 files in ``golden/inputs.tar.xz``);
- ``av2_digest.json``: digests of the same for the real AV2 sample in ``../shared/data`` (only
  digests: the real data is never committed);
- ``model.npz``: outputs, losses and gradient norms of every Table 1 row (and the residual loop)
  at hidden 128, with weights drawn from each tensor's *name* (no stored weights: the names and
  shapes are the frozen interface that official weights are mapped through), in float32 as
  computed on the machine that checked them against the official model;
- ``model64.npz``: the same in float64 (the same weights, widened): a reference every CPU kind
  reproduces to ~1e-13, so the model's math is checked tightly on any machine;
- ``model_budget.json``: per array, how far float32 may lie from ``model64.npz``
  (:data:`BUDGET_FACTOR` times the deviation measured under every kernel setting of the machine
  that wrote it), since each CPU kind rounds float32 sums its own way; ``model.npz``, computed
  on another CPU kind, is held to it as a cross-CPU check.
"""

from __future__ import annotations

import dataclasses
import hashlib
import tarfile
import zlib
from pathlib import Path
from typing import Any

import numpy as np
import torch

from ftgn.modeling.collate import Sample, collate
from ftgn.modeling.model import ModelConfig, build_model
from ftgn.pipeline.augment import AugmentParams, apply_augmentation
from ftgn.pipeline.config import SceneConfig, av2_scene_config
from ftgn.pipeline.format_registry import get_format
from ftgn.pipeline.maps import MapStore
from ftgn.pipeline.records import SceneRecord
from ftgn.pipeline.vectors import vectorize

GOLDEN = Path(__file__).parent / "data" / "golden"
TINY = Path(__file__).parent / "data" / "av1_tiny"
INPUTS_TAR = GOLDEN / "inputs.tar.xz"
BUDGET_FACTOR = 4.0
"""Float32 budget over the largest deviation measured: across the kernel settings and CPU kinds
measured, one array's float32-vs-float64 deviation varied up to ~3x (losses, with four values,
up to 28x: their budget floor is :data:`FLOAT32_RTOL`)."""
RELATIVE_KEYS = ("grad_norms", "losses")
"""Arrays of values of very different sizes (a gradient norm per parameter, the loss terms):
their float32 budget is per element, relative to each value, not of the array's largest."""
FLOAT32_RTOL = 1e-5
"""Relative floor of every float32 budget (of the array's largest magnitude): ~100 float32 ulps."""
FLOAT64_RTOL = 1e-10
"""Float64 against ``model64.npz``, of each array's largest magnitude: every kernel setting
measured stayed within 3e-13 (the official loop's ten attention steps amplify rounding ~300x)."""
MODEL_CONFIGS: dict[str, ModelConfig] = {
    **{f"row{r}": ModelConfig.table1_row(r) for r in range(1, 8)},
    "row7-residual": dataclasses.replace(ModelConfig.table1_row(7), tg_residual=True),
}


def unpack_inputs(dest: Path) -> Path:
    """The golden AV1 inputs (synthetic release layout) unpacked under ``dest``; returns the root."""
    with tarfile.open(INPUTS_TAR, "r:xz") as tar:
        tar.extractall(dest, filter="data")
    return dest / "av1"


def av1_inputs(raw: Path) -> list[tuple[str, Path, Path]]:
    """(split, csv, maps folder) of every golden AV1 input: the tiny fixture, then the synth."""
    out = []
    for root in (TINY, raw):
        for split, folder in (("train", "train"), ("val", "val"), ("test", "test_obs")):
            for f in sorted((root / folder / "data").glob("*.csv"), key=lambda p: int(p.stem)):
                out.append((split, f, root / "map_files"))
    return out


def build_av1_scenes(raw: Path) -> list[SceneRecord]:
    fmt = get_format("av1")
    stores: dict[Path, MapStore] = {}
    scenes = []
    for split, path, maps in av1_inputs(raw):
        store = stores.setdefault(maps, fmt.open_maps(fmt.map_files(maps)))
        scenes.append(fmt.read_scene(path, split, SceneConfig(), store))
    return scenes


def build_av2_scene(shared: Path) -> SceneRecord:
    path = next((shared / "av2").glob("*/scenario_*.parquet"))
    fmt = get_format("av2")
    return fmt.read_scene(path, "train", av2_scene_config(), fmt.open_maps({}))


LANE_LABEL_FIELDS = ("lane_type", "lane_left_mark", "lane_right_mark")
"""Record fields added with shard schema v2, after the AV1 goldens were frozen: AV1 lanes hold
constants there (VEHICLE, UNKNOWN; test_golden checks them), so the AV1 fixtures leave them out."""


def scene_arrays(scene: SceneRecord, *, lane_labels: bool = True) -> dict[str, np.ndarray]:
    """Every field of a record and of its vectors as arrays (strings joined by newlines);
    without the :data:`LANE_LABEL_FIELDS` unless ``lane_labels``."""
    out: dict[str, np.ndarray] = {}
    for f in dataclasses.fields(scene):
        if f.name in LANE_LABEL_FIELDS and not lane_labels:
            continue
        v = getattr(scene, f.name)
        if isinstance(v, np.ndarray):
            out[f.name] = v
        elif isinstance(v, tuple):
            out[f.name] = np.array("\n".join(v))
        else:
            out[f.name] = np.array(v)
    vec = vectorize(scene)
    out["vectors.values"] = vec.values
    out["vectors.polyline_offsets"] = vec.polyline_offsets
    return out


def array_digest(a: np.ndarray) -> dict[str, Any]:
    """Exact sha256 for integers, bools and strings; moments for floats (compared with a
    tolerance, since a faithful refactor may round differently in the last bit)."""
    a = np.asarray(a)
    if a.dtype.kind == "f":
        v = a.astype(np.float64).ravel()
        return {
            "dtype": str(a.dtype), "shape": list(a.shape), "sum": float(v.sum()),
            "abs_sum": float(np.abs(v).sum()), "sq_sum": float((v * v).sum()),
            "weighted": float((v * np.arange(v.size) % 7).sum()) if v.size else 0.0,
        }  # fmt: skip
    return {
        "dtype": str(a.dtype), "shape": list(a.shape),
        "sha256": hashlib.sha256(np.ascontiguousarray(a).tobytes()).hexdigest(),
    }  # fmt: skip


# --------------------------------------------------------------------------- model


def golden_weights(model: torch.nn.Module) -> None:
    """Fill every parameter from a generator seeded by its name (independent of construction
    order): N(0, 1/fan_in) for matrices, N(0, 0.1²) for vectors, 1 + N(0, 0.1²) for norm gains."""
    with torch.no_grad():
        for name, p in model.named_parameters():
            rng = np.random.default_rng(zlib.crc32(name.encode()))
            noise = rng.standard_normal(tuple(p.shape))
            if p.ndim >= 2:
                value = noise / np.sqrt(p.shape[-1])
            elif name.endswith("norm.weight"):
                value = 1.0 + 0.1 * noise
            else:
                value = 0.1 * noise
            p.copy_(torch.from_numpy(value.astype(np.float32)))


def golden_samples(scenes: list[SceneRecord], *, deferred: bool = False) -> list[Sample]:
    """Samples of the scenes with a future; every other one augmented with fixed parameters.
    ``deferred``: the vectors left to ``collate`` (as the stream yields them: made and augmented
    for the whole batch there), else made here per scene."""
    out = []
    for i, s in enumerate(x for x in scenes if x.future_xy.shape[0]):
        vectors, future, variant, params = vectorize(s), s.future_xy, -1, None
        if i % 2:
            rng = np.random.default_rng(i)
            params = AugmentParams(
                scale=float(rng.uniform(0.75, 1.25)),
                offsets=(0.2 * rng.standard_normal((vectors.num_polylines, 2))).astype(np.float32),
            )
            vectors, future = apply_augmentation(vectors, future, params)
            variant = 0
        if deferred:
            out.append(Sample(scene=s, vectors=None, future_xy=future, variant=variant,
                              augment=params))  # fmt: skip
        else:
            out.append(Sample(scene=s, vectors=vectors, future_xy=future, variant=variant))
    return out


def batch_arrays(samples: list[Sample], config: ModelConfig) -> dict[str, np.ndarray]:
    batch = collate(samples, config)
    arrays = {
        f.name: getattr(batch, f.name).numpy()
        for f in dataclasses.fields(batch)
        if isinstance(getattr(batch, f.name), torch.Tensor)
    }
    # The golden batch holds the dense forms derived from the edges and the vector rows.
    for shipped in ("edge_nodes", "edge_counts", "agent_vectors", "lane_vectors", "vector_counts"):
        del arrays[shipped]
    derived = {"adjacency": batch.adjacency.numpy(), "step_mask": batch.step_mask.numpy(),
               "vectors": batch.vectors.numpy(), "vector_mask": batch.vector_mask.numpy()}  # fmt: skip
    return {**arrays, **derived}


def model_outputs(
    name: str, samples: list[Sample], dtype: torch.dtype = torch.float32
) -> dict[str, np.ndarray]:
    """Eval-mode outputs of the whole batch, then train-mode losses and gradient norms; the
    model and batch in ``dtype`` (the same float32 weights, widened for float64)."""
    config = MODEL_CONFIGS[name]
    torch.manual_seed(0)
    model = build_model(config)
    golden_weights(model)
    model.to(dtype)
    batch = collate(samples, config).to(dtype=dtype)
    model.eval()
    with torch.no_grad():
        out = model(batch)
    result = {
        "trajectories": out.trajectories.numpy(),
        "logits": out.logits.numpy(),
        "probabilities": out.probabilities.numpy(),
        "goals": out.goals.numpy(),
    }
    model.train()
    out = model(batch)
    losses = model.loss(batch, out)
    losses["total"].backward()  # type: ignore[no-untyped-call]  # untyped in torch's stubs
    result["train_trajectories"] = out.trajectories.detach().numpy()
    result["losses"] = np.array(
        [float(losses[k].detach()) for k in ("traj", "goal", "score", "total")]
    )
    names = [n for n, p in model.named_parameters() if p.grad is not None]
    result["grad_names"] = np.array("\n".join(names))
    result["grad_norms"] = np.array(
        [float(p.grad.norm()) for n, p in model.named_parameters() if p.grad is not None]
    )
    return result


def single_scene_trajectories(
    name: str, samples: list[Sample], dtype: torch.dtype = torch.float32
) -> list[np.ndarray]:
    """Eval-mode trajectories of each scene alone (batch 1), the model in ``dtype``."""
    config = MODEL_CONFIGS[name]
    model = build_model(config)
    golden_weights(model)
    model.to(dtype)
    model.eval()
    with torch.no_grad():
        return [model(collate([s], config)).trajectories[0].numpy() for s in samples]


def float_outputs(samples: list[Sample], dtype: torch.dtype) -> dict[str, np.ndarray]:
    """Every float array of :func:`model_outputs` of every config, as ``row/key``, and each
    scene's batch-of-one trajectories as ``row/single``: what ``model64.npz`` holds in float64."""
    out: dict[str, np.ndarray] = {}
    for name in MODEL_CONFIGS:
        for key, value in model_outputs(name, samples, dtype).items():
            if key != "grad_names":
                out[f"{name}/{key}"] = value
        out[f"{name}/single"] = np.stack(single_scene_trajectories(name, samples, dtype))
    return out
