"""Competition h5: round trip, and the layout of argoverse-api's generate_forecasting_h5."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import h5py
import numpy as np
import pytest

from ftgn.modeling.export import DATASET_NAME, read_forecasting_h5, write_forecasting_h5

# The writer's inputs: per sequence id, the (K, T, 2) trajectories and the K probabilities.
Trajs = dict[int | str, np.ndarray]
Probs = dict[int | str, Any]  # arrays or lists of floats


def _data(rng: np.random.Generator) -> tuple[Trajs, Probs]:
    trajs: Trajs = {
        25: rng.normal(size=(6, 30, 2)) * 1000 + 2000,
        "3": rng.normal(size=(1, 30, 2)),
        7: rng.normal(size=(9, 30, 2)),
    }
    probs: Probs = {k: rng.random(v.shape[0]) for k, v in trajs.items()}
    return trajs, probs


def test_round_trip_with_probabilities(tmp_path: Path) -> None:
    trajs, probs = _data(np.random.default_rng(0))
    path = write_forecasting_h5(tmp_path / "out", trajs, probs, filename="sub")
    assert path == tmp_path / "out" / "sub.h5"
    got_t, got_p = read_forecasting_h5(path)
    assert got_p is not None
    assert list(got_t) == [25, 3, 7] == list(got_p)
    for key, sid in zip(trajs, got_t, strict=True):
        np.testing.assert_array_equal(got_t[sid], trajs[key].astype(np.float32))
        np.testing.assert_array_equal(got_p[sid], probs[key])
    assert [p.name for p in path.parent.iterdir()] == ["sub.h5"]  # no temp file left behind


def test_round_trip_without_probabilities(tmp_path: Path) -> None:
    trajs, _ = _data(np.random.default_rng(1))
    got_t, got_p = read_forecasting_h5(write_forecasting_h5(tmp_path, trajs))
    assert got_p is None
    assert got_t[7].shape == (9, 30, 2)


@pytest.mark.parametrize("with_probs", [True, False], ids=["probs", "no-probs"])
def test_layout_matches_competition_format(tmp_path: Path, with_probs: bool) -> None:
    trajs: Trajs = {
        11: np.arange(2 * 30 * 2, dtype=np.float64).reshape(2, 30, 2) + 0.1,
        4: -np.ones((1, 30, 2)),
    }
    probs: Probs | None = {11: [0.75, 0.25], 4: [1.0]} if with_probs else None
    path = write_forecasting_h5(tmp_path, trajs, probs)
    assert path.name == "argoverse_forecasting_baseline.h5"
    with h5py.File(path, "r") as hf:
        assert list(hf.keys()) == [DATASET_NAME] == ["argoverse_forecasting"]
        ds = hf[DATASET_NAME]
        assert ds.dtype == np.float64
        assert ds.shape == (90, 4 if with_probs else 3)
        assert ds.compression == "gzip" and ds.compression_opts == 9
        assert ds.chunks is not None
        rows = ds[()]
    # Rows: [seq_id, x, y(, prob)], sequences in given order, trajectory-major, time-minor.
    expected = []
    for sid, tr in trajs.items():
        for k, t in enumerate(tr):
            for x, y in t:
                row = [sid, np.float32(x), np.float32(y)]
                expected.append(row + ([probs[sid][k]] if probs else []))
    np.testing.assert_array_equal(rows, np.array(expected, dtype=np.float64))
    assert rows[1, 1] == np.float64(np.float32(2.1)) != 2.1  # coordinates rounded to float32


def test_overwrite_is_atomic_and_bad_input_leaves_old_file(tmp_path: Path) -> None:
    first = write_forecasting_h5(tmp_path, {1: np.zeros((1, 30, 2))})
    with pytest.raises(ValueError):
        write_forecasting_h5(tmp_path, {2: np.zeros((1, 29, 2))})
    assert read_forecasting_h5(first)[0].keys() == {1}
    write_forecasting_h5(tmp_path, {2: np.zeros((2, 30, 2))})
    assert read_forecasting_h5(first)[0].keys() == {2}
    assert len(list(tmp_path.iterdir())) == 1


@pytest.mark.parametrize(
    ("trajs", "probs"),
    [
        ({}, None),
        ({"abc": np.zeros((1, 30, 2))}, None),
        ({-1: np.zeros((1, 30, 2))}, None),
        ({1: np.zeros((0, 30, 2))}, None),
        ({1: np.zeros((2, 30, 2))}, {1: [1.0]}),
        ({1: np.zeros((2, 30, 2))}, {}),
    ],
    ids=["empty", "non-integer-id", "negative-id", "zero-k", "prob-count", "missing-probs"],
)
def test_rejects_bad_input(tmp_path: Path, trajs: Trajs, probs: Probs | None) -> None:
    with pytest.raises(ValueError):
        write_forecasting_h5(tmp_path, trajs, probs)
    assert list(tmp_path.iterdir()) == []
