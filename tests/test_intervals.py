"""Seeds' spread and paired bootstrap intervals (modeling/intervals.py)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ftgn.modeling.intervals import compare_models, paired_bootstrap, seed_summary


def test_pairing_cancels_the_scenes_spread() -> None:
    """b = a + 0.5 on every scene: each resample's difference is 0.5 exactly, however much the
    scenes themselves spread (an unpaired bootstrap would give an interval as wide as they do)."""
    a = np.random.default_rng(0).exponential(3.0, 500)
    ci = paired_bootstrap(a, a + 0.5)
    assert ci.difference == pytest.approx(0.5)
    assert ci.low == pytest.approx(0.5) and ci.high == pytest.approx(0.5)
    assert ci.excludes_zero
    same = paired_bootstrap(a, a)
    assert (same.difference, same.low, same.high) == (0.0, 0.0, 0.0) and not same.excludes_zero


def test_interval_covers_the_true_difference() -> None:
    """Over 200 simulated comparisons with a known mean difference (0.1, per-scene noise sd 1,
    300 scenes), the 95% interval holds it in about 95% of them."""
    rng = np.random.default_rng(1)
    hits = 0
    for trial in range(200):
        a = rng.normal(2.0, 1.0, 300)
        b = a + 0.1 + rng.normal(0.0, 1.0, 300)
        ci = paired_bootstrap(a, b, resamples=400, seed=trial)
        hits += ci.low <= 0.1 <= ci.high
    assert 0.90 <= hits / 200 <= 0.99


def test_seeds_widen_the_interval() -> None:
    """Seeds whose means differ put their spread into the interval; one seed each gives the plain
    paired bootstrap."""
    rng = np.random.default_rng(2)
    scenes = rng.normal(3.0, 1.0, 400)
    a = np.stack([scenes + s for s in (-0.2, 0.0, 0.2)])  # three seeds of model A
    b = np.stack([scenes - 0.1 + s for s in (-0.2, 0.0, 0.2)])
    one = paired_bootstrap(a[1], b[1])
    three = paired_bootstrap(a, b)
    assert one.high - one.low < 1e-9  # the same scenes shifted: no noise left
    assert three.high - three.low > 0.1
    assert three.difference == pytest.approx(-0.1)
    assert paired_bootstrap(a, b) == three  # the same seed, the same interval


def test_seed_summary_and_compare_models() -> None:
    s = seed_summary(np.array([[1.0, 3.0], [3.0, 5.0]]))  # per-seed means 2 and 4
    # pytest.approx equals a float at run time; mypy sees no overlap between the tuples.
    assert (s.mean, s.sd, s.seeds) == (3.0, pytest.approx(np.sqrt(2.0)), 2)  # type: ignore[comparison-overlap]
    assert seed_summary(np.array([[1.0, 3.0]])).sd == 0.0
    rng = np.random.default_rng(3)
    base = [{"minFDE": rng.normal(3, 1, 50), "MR": rng.integers(0, 2, 50).astype(float)}
            for _ in range(2)]  # fmt: skip
    better = [{k: v - (0.5 if k == "minFDE" else 0.0) for k, v in run.items()} for run in base]
    out = compare_models({"1": base, "7": better}, "1", ("minFDE", "MR"))
    assert "vs_reference" not in out["1"] and out["7"]["seeds"] == 2
    d = out["7"]["vs_reference"]
    assert isinstance(d, dict)
    assert d["minFDE"]["difference"] == pytest.approx(-0.5)
    # each model's seeds are drawn on their own: the two seeds' spread is in the interval
    assert d["minFDE"]["low"] < -0.5 < d["minFDE"]["high"] < 0.0
    assert d["MR"]["low"] <= 0.0 <= d["MR"]["high"]
    with pytest.raises(ValueError, match="reference"):
        compare_models({"1": base}, "7", ("minFDE",))
    with pytest.raises(ValueError, match="scenes"):
        paired_bootstrap(np.zeros(3), np.zeros(4))


@settings(max_examples=40, deadline=None)
@given(st.lists(st.floats(-50, 50), min_size=2, max_size=40), st.floats(-5, 5))
def test_interval_holds_the_point_estimate_and_shifts_with_it(values: list[float], shift: float
                                                              ) -> None:  # fmt: skip
    """The interval lies within the largest per-scene differences, and adding c to every b
    moves it by c."""
    a = np.array(values)
    b = a[::-1].copy()
    ci = paired_bootstrap(a, b, resamples=300)
    d = b - a
    assert d.min() - 1e-9 <= ci.low <= ci.high <= d.max() + 1e-9
    moved = paired_bootstrap(a, b + shift, resamples=300)
    assert moved.low == pytest.approx(ci.low + shift, abs=1e-6)
    assert moved.high == pytest.approx(ci.high + shift, abs=1e-6)
