"""Metrics vs hand-computed cases and vs a literal, loop-based reading of the spec (§4)."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any, cast

import numpy as np
import numpy.typing as npt
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ftgn.modeling.metrics import (
    BASE_KEYS,
    METRIC_KEYS,
    MetricAccumulator,
    batch_metrics,
    forecasting_metrics,
)

LN20 = math.log(20.0)  # -ln(0.05), the clip of the p-metrics


def _gt(t: int = 30) -> npt.NDArray[np.float64]:
    steps = np.arange(t, dtype=np.float64)
    return np.stack([steps, 2.0 * steps], axis=1)


def const(dx: float, dy: float, t: int = 30) -> npt.NDArray[np.float64]:
    """Constant offset from the gt: ADE = FDE = |d|."""
    out: npt.NDArray[np.float64] = _gt(t) + np.array([dx, dy])
    return out


def ramp(dx: float, dy: float, t: int = 30) -> npt.NDArray[np.float64]:
    """Offset growing linearly to d at the last step: FDE = |d|, ADE = |d| (t + 1) / (2 t)."""
    out: npt.NDArray[np.float64] = _gt(t) + (np.arange(1, t + 1) / t)[:, None] * np.array([dx, dy])
    return out


def probs_metrics(ade: float, fde: float, p: float, thr: float = 2.0) -> dict[str, float]:
    """Expected metrics of one scene whose min-FDE trajectory has ADE/FDE and normalized p."""
    nll = min(-math.log(p), LN20)
    return {
        "minADE": ade,
        "minFDE": fde,
        "MR": float(fde > thr),
        "p-minADE": nll + ade,
        "p-minFDE": nll + fde,
        "p-MR": 1.0 if fde > thr else 1.0 - p,
        "brier-minADE": (1 - p) ** 2 + ade,
        "brier-minFDE": (1 - p) ** 2 + fde,
    }


def base_metrics(ade: float, fde: float, thr: float = 2.0) -> dict[str, float]:
    return {"minADE": ade, "minFDE": fde, "MR": float(fde > thr)}


R30 = 31 / 60  # ADE factor of a 30-step ramp
EIGHT = [const(x, 0) for x in (5, 4, 3, 2.5, 6, 7, 0.5, 8)]

# (trajectories, probabilities, kwargs, expected)
CASES: dict[str, tuple[list[np.ndarray], list[float] | None, dict[str, Any], dict[str, float]]] = {
    "perfect": ([const(0, 0)], [1.0], {}, probs_metrics(0.0, 0.0, 1.0)),
    "all-miss": (
        [const(3, 0), const(0, 4), const(5, 0)],
        [0.2, 0.5, 0.3],
        {},
        probs_metrics(3.0, 3.0, 0.2),
    ),
    "tie-higher-prob-wins": (
        [const(1, 0), ramp(0, 1)],
        [0.3, 0.7],
        {},
        probs_metrics(R30, 1.0, 0.7),
    ),
    "tie-higher-prob-wins-reversed": (
        [const(1, 0), ramp(0, 1)],
        [0.7, 0.3],
        {},
        probs_metrics(1.0, 1.0, 0.7),
    ),
    "tie-equal-prob-first-given-wins": (
        [const(1, 0), ramp(0, 1)],
        [0.5, 0.5],
        {},
        probs_metrics(1.0, 1.0, 0.5),
    ),
    "tie-no-probs-first-wins": ([ramp(1, 0), const(0, 1)], None, {}, base_metrics(R30, 1.0)),
    "minADE-is-of-min-FDE-traj": (
        [const(0.5, 0), ramp(0, 0.75)],
        [0.5, 0.5],
        {},
        probs_metrics(0.5, 0.5, 0.5),  # not the smaller ADE 0.75 * R30
    ),
    "unsorted-probs": (
        [const(1.5, 0), const(0, 0.5), const(2.5, 0)],
        [0.1, 0.6, 0.3],
        {},
        probs_metrics(0.5, 0.5, 0.6),
    ),
    "more-than-6-lowest-prob-dropped": (
        EIGHT,
        [0.15] * 6 + [0.05, 0.05],
        {},
        probs_metrics(2.5, 2.5, 1 / 6),
    ),
    "more-than-6-no-probs-first-6": (EIGHT, None, {}, base_metrics(2.5, 2.5)),
    "more-than-6-top-prob-last": (
        [const(x, 0) for x in (5, 4, 3, 2.5, 6, 7, 8, 0.5)],
        [0.1] * 7 + [0.3],
        {},
        probs_metrics(0.5, 0.5, 0.3 / 0.8),
    ),
    "fewer-than-6": ([const(1, 0), const(0, 3)], [0.25, 0.75], {}, probs_metrics(1, 1, 0.25)),
    "probs-not-summing-to-1": ([const(1, 0), const(0, 3)], [2, 6], {}, probs_metrics(1, 1, 0.25)),
    "p-clipped-at-0.05": (
        [const(0.5, 0), const(3, 0)],
        [0.01, 0.99],
        {},
        probs_metrics(0.5, 0.5, 0.01),
    ),
    "p-just-above-clip": (
        [const(0.5, 0), const(3, 0)],
        [0.1, 0.9],
        {},
        probs_metrics(0.5, 0.5, 0.1),
    ),
    "fde-equal-threshold-is-no-miss": (
        [const(2, 0), const(0, 2.5)],
        [0.5, 0.5],
        {},
        probs_metrics(2.0, 2.0, 0.5),
    ),
    "k1-mode-keeps-top-prob-only": (
        [const(3, 0), const(1, 0)],
        [0.6, 0.4],
        {"max_guesses": 1},
        probs_metrics(3.0, 3.0, 1.0),
    ),
    "custom-miss-threshold": (
        [const(1.5, 0)],
        [1.0],
        {"miss_threshold_m": 1.0},
        probs_metrics(1.5, 1.5, 1.0, thr=1.0),
    ),
    "horizon-60-av2": ([ramp(0, 3, t=60)], None, {"horizon": 60}, base_metrics(3 * 61 / 120, 3)),
    "steps-after-horizon-ignored": (
        [np.concatenate([const(1, 0), const(50, 0, t=40)[30:]])],
        [1.0],
        {},
        probs_metrics(1.0, 1.0, 1.0),
    ),
}


def _gt_for(trajs: list[np.ndarray]) -> np.ndarray:
    return _gt(trajs[0].shape[0])


def _run(
    impl: str, trajs: list[np.ndarray], probs: list[float] | None, kw: dict[str, Any]
) -> dict[str, float]:
    gt = _gt_for(trajs)
    if impl == "dict":
        return forecasting_metrics(
            {"s": np.stack(trajs)}, {"s": gt}, None if probs is None else {"s": probs}, **kw
        )
    res = batch_metrics(
        np.stack(trajs)[None], gt[None], None if probs is None else np.array([probs]), **kw
    )
    return {k: float(v[0]) for k, v in res.items()}


@pytest.mark.parametrize("impl", ["dict", "batch"])
@pytest.mark.parametrize("case", list(CASES), ids=list(CASES))
def test_hand_computed(case: str, impl: str) -> None:
    trajs, probs, kw, expected = CASES[case]
    got = _run(impl, trajs, probs, kw)
    assert set(got) == set(expected)
    for key, want in expected.items():
        assert got[key] == pytest.approx(want, abs=1e-12), key


def test_mean_over_scenes_with_varying_k() -> None:
    cases = {n: c for n, c in CASES.items() if not c[2] and c[1] is not None}
    preds = {n: np.stack(c[0]) for n, c in cases.items()}
    gts = {n: _gt_for(c[0]) for n, c in cases.items()}
    probs = {n: np.asarray(c[1], np.float64) for n, c in cases.items()}
    got = forecasting_metrics(preds, gts, probs)
    for key in METRIC_KEYS:
        want = sum(c[3][key] for c in cases.values()) / len(cases)
        assert got[key] == pytest.approx(want, abs=1e-12), key
    # Scenes are taken in gt order; extra predictions are ignored.
    preds["unused"] = preds["perfect"] + 100.0
    assert forecasting_metrics(preds, gts, probs) == got


def test_no_probabilities_gives_base_keys_only() -> None:
    got = forecasting_metrics({1: np.stack([const(1, 0)])}, {1: _gt()}, None)
    assert tuple(got) == BASE_KEYS


def test_float32_probabilities_are_computed_in_float64() -> None:
    p32 = np.array([0.3, 0.7], np.float32)
    trajs = np.stack([const(3, 0), const(0, 4)])
    a = forecasting_metrics({0: trajs}, {0: _gt()}, {0: p32})
    b = forecasting_metrics({0: trajs}, {0: _gt()}, {0: p32.astype(np.float64).tolist()})
    assert a == b
    assert all(isinstance(v, float) for v in a.values())


def test_batch_accepts_torch_tensors() -> None:
    torch = pytest.importorskip("torch")
    rng = np.random.default_rng(0)
    traj, gt, p = rng.normal(size=(3, 6, 30, 2)), rng.normal(size=(3, 30, 2)), rng.random((3, 6))
    want = batch_metrics(traj, gt, p)
    got = batch_metrics(torch.from_numpy(traj).float(), torch.from_numpy(gt).float(), p)
    for key in METRIC_KEYS:
        np.testing.assert_allclose(got[key], want[key], atol=1e-5)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"traj": np.zeros((2, 6, 30)), "gt": np.zeros((2, 30, 2))}, "traj"),
        ({"traj": np.zeros((2, 6, 30, 2)), "gt": np.zeros((3, 30, 2))}, "gt"),
        ({"traj": np.zeros((2, 6, 20, 2)), "gt": np.zeros((2, 30, 2))}, "steps"),
        ({"traj": np.zeros((2, 6, 30, 2)), "gt": np.zeros((2, 30, 2)), "probs": np.ones(6)}, "p"),
    ],
    ids=["traj-rank", "batch-mismatch", "too-short", "probs-shape"],
)
def test_batch_rejects_bad_shapes(kwargs: dict[str, Any], match: str) -> None:
    with pytest.raises(ValueError, match=match):
        batch_metrics(**kwargs)


# ---------------------------------------------------------------------------------------------
# Accumulator


def _random_batch(rng: np.random.Generator, b: int, k: int = 6) -> tuple[np.ndarray, ...]:
    gt = rng.normal(size=(b, 30, 2)) * 10
    traj = gt[:, None] + rng.normal(size=(b, k, 30, 2)) * 1.5
    return traj, gt, rng.random((b, k)) + 0.01


def test_accumulator_matches_forecasting_metrics_exactly() -> None:
    rng = np.random.default_rng(1)
    traj, gt, p = _random_batch(rng, 20)
    acc = MetricAccumulator()
    for lo in range(0, 20, 7):
        acc.update(batch_metrics(traj[lo : lo + 7], gt[lo : lo + 7], p[lo : lo + 7]))
    want = forecasting_metrics(dict(enumerate(traj)), dict(enumerate(gt)), dict(enumerate(p)))
    assert acc.compute() == want


def test_accumulator_merge_and_state() -> None:
    rng = np.random.default_rng(2)
    traj, gt, p = _random_batch(rng, 12)
    whole = MetricAccumulator()
    whole.update(batch_metrics(traj, gt, p))
    a, b = MetricAccumulator(), MetricAccumulator()
    a.update(batch_metrics(traj[:5], gt[:5], p[:5]))
    b.update(batch_metrics(traj[5:], gt[5:], p[5:]))
    reduced = a.state() + b.state()  # what an all-reduce(sum) does
    a.merge(b)
    assert a.compute() == pytest.approx(whole.compute(), abs=1e-12)
    c = MetricAccumulator()
    c.load_state(reduced)
    assert c.compute() == pytest.approx(whole.compute(), abs=1e-12)
    assert c.state()[1].tolist() == [12.0] * len(METRIC_KEYS)
    c.reset()
    assert c.compute() == {}


def test_accumulator_leaves_out_unseen_keys_and_rejects_unknown() -> None:
    rng = np.random.default_rng(3)
    traj, gt, _ = _random_batch(rng, 4)
    acc = MetricAccumulator()
    acc.update(batch_metrics(traj, gt, None))
    assert tuple(acc.compute()) == BASE_KEYS
    with pytest.raises(KeyError):
        acc.update({"DAC": np.ones(2)})
    with pytest.raises(ValueError):
        acc.merge(np.zeros(len(METRIC_KEYS)))


# ---------------------------------------------------------------------------------------------
# Reference: a plain loop over scenes that follows the spec text literally.


def reference_per_scene(
    preds: Mapping[Any, Sequence[np.ndarray] | np.ndarray],
    gts: Mapping[Any, np.ndarray],
    probs: Mapping[Any, Sequence[float] | np.ndarray] | None,
    max_guesses: int,
    horizon: int,
    miss_threshold: float,
) -> dict[str, list[float]]:
    out: dict[str, list[float]] = {k: [] for k in METRIC_KEYS}
    for key, gt in gts.items():
        trajs = list(preds[key])
        n_kept = min(max_guesses, len(trajs))
        if probs is not None:
            p_all = [float(x) for x in probs[key]]
            order = sorted(range(len(p_all)), key=lambda j: -p_all[j])[:n_kept]  # stable
            kept = [p_all[j] for j in order]
            total = 0.0
            for x in kept:
                total += x
            p_norm = [x / total for x in kept]
        else:
            order = list(range(n_kept))
        best_pos, best_fde = 0, math.inf
        g_end = (float(gt[horizon - 1][0]), float(gt[horizon - 1][1]))
        for pos, j in enumerate(order):
            end = trajs[j][horizon - 1]
            fde = math.sqrt((float(end[0]) - g_end[0]) ** 2 + (float(end[1]) - g_end[1]) ** 2)
            if fde < best_fde:
                best_pos, best_fde = pos, fde
        best = trajs[order[best_pos]]
        total_err = 0.0
        for i in range(horizon):
            total_err += math.sqrt(
                (float(best[i][0]) - float(gt[i][0])) ** 2
                + (float(best[i][1]) - float(gt[i][1])) ** 2
            )
        ade = total_err / horizon
        miss = best_fde > miss_threshold
        out["minADE"].append(ade)
        out["minFDE"].append(best_fde)
        out["MR"].append(1.0 if miss else 0.0)
        if probs is not None:
            pj = p_norm[best_pos]
            nll = min(-math.log(pj) if pj > 0 else math.inf, -math.log(0.05))
            out["p-minADE"].append(nll + ade)
            out["p-minFDE"].append(nll + best_fde)
            out["p-MR"].append(1.0 if miss else 1.0 - pj)
            out["brier-minADE"].append((1.0 - pj) ** 2 + ade)
            out["brier-minFDE"].append((1.0 - pj) ** 2 + best_fde)
    return {k: v for k, v in out.items() if v}


def _means(per_scene: dict[str, list[float]]) -> dict[str, float]:
    return {k: sum(v) / len(v) for k, v in per_scene.items()}


def _make_scene(
    rng: np.random.Generator, k: int, t: int, with_probs: bool
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    gt = np.cumsum(rng.normal(size=(t, 2)), axis=0) * 3.0
    traj = gt[None] + rng.normal(size=(k, t, 2)) * rng.choice([0.3, 1.0, 2.0, 4.0])
    p = None
    if with_probs:
        mode = rng.integers(3)
        if mode == 0:
            p = rng.random(k) + 1e-3
        elif mode == 1:  # probability ties
            p = rng.choice([0.01, 0.04, 0.05, 0.2, 0.5], size=k)
        else:  # a float32 softmax, as a model would emit
            z = rng.normal(size=k).astype(np.float32) * 2
            p = (np.exp(z) / np.exp(z).sum()).astype(np.float32)
    if k > 1:
        for _ in range(rng.integers(0, 3)):
            src, dst = rng.choice(k, size=2, replace=False)
            if rng.random() < 0.5:
                traj[dst] = traj[src]  # exact duplicate: FDE and ADE tie
            else:
                traj[dst, t - 1] = traj[src, t - 1]  # same endpoint only: FDE tie, ADE differs
            if p is not None and rng.random() < 0.5:
                p[dst] = p[src]
    return traj, gt, p


scene_params = st.fixed_dictionaries(
    {
        "seed": st.integers(0, 2**32 - 1),
        "n_scenes": st.integers(1, 6),
        "horizon": st.sampled_from([1, 5, 30]),
        "extra_steps": st.integers(0, 3),
        "max_guesses": st.integers(1, 7),
        "with_probs": st.booleans(),
        "threshold": st.sampled_from([0.5, 2.0, 5.0]),
    }
)


@settings(max_examples=150, deadline=None)
@given(params=scene_params)
def test_forecasting_metrics_matches_reference(params: dict[str, Any]) -> None:
    rng = np.random.default_rng(params["seed"])
    t = params["horizon"] + params["extra_steps"]
    preds, gts, probs = {}, {}, {}
    for i in range(params["n_scenes"]):
        traj, gt, p = _make_scene(rng, int(rng.integers(1, 10)), t, params["with_probs"])
        key = f"seq{rng.integers(10**6)}_{i}"
        preds[key], gts[key], probs[key] = traj, gt, p
    kw = {
        "max_guesses": params["max_guesses"],
        "horizon": params["horizon"],
        "miss_threshold_m": params["threshold"],
    }
    p_map = cast(dict[str, np.ndarray], probs) if params["with_probs"] else None  # no None
    got = forecasting_metrics(preds, gts, p_map, **kw)
    want = _means(
        reference_per_scene(
            preds,
            gts,
            p_map,
            params["max_guesses"],
            params["horizon"],
            params["threshold"],
        )
    )
    assert set(got) == set(want)
    for key in want:
        assert abs(got[key] - want[key]) < 1e-9, key


@settings(max_examples=150, deadline=None)
@given(params=scene_params, k=st.integers(1, 9))
def test_batch_metrics_matches_reference(params: dict[str, Any], k: int) -> None:
    rng = np.random.default_rng(params["seed"])
    t = params["horizon"] + params["extra_steps"]
    scenes = [_make_scene(rng, k, t, params["with_probs"]) for _ in range(params["n_scenes"])]
    traj = np.stack([s[0] for s in scenes])
    gt = np.stack([s[1] for s in scenes])
    p = np.stack([cast(np.ndarray, s[2]) for s in scenes]) if params["with_probs"] else None
    kw = {
        "max_guesses": params["max_guesses"],
        "horizon": params["horizon"],
        "miss_threshold_m": params["threshold"],
    }
    got = batch_metrics(traj, gt, p, **kw)
    ref = reference_per_scene(
        dict(enumerate(traj)),
        dict(enumerate(gt)),
        None if p is None else dict(enumerate(p)),
        params["max_guesses"],
        params["horizon"],
        params["threshold"],
    )
    assert set(got) == set(ref)
    for key, values in ref.items():
        assert got[key].shape == (len(scenes),)
        assert np.max(np.abs(got[key] - np.array(values))) < 1e-9, key
    # The dict form and the accumulator give the same means as the batch form.
    acc = MetricAccumulator()
    acc.update(got)
    dict_form = forecasting_metrics(
        dict(enumerate(traj)), dict(enumerate(gt)), None if p is None else dict(enumerate(p)), **kw
    )
    assert acc.compute() == dict_form
