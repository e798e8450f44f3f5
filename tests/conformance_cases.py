"""The cases of ``test_reader_conformance.py``: one raw folder per input format in its release
layout, and what the suite needs to know about each format (its reader, its table-schema error,
how to add, damage or poison an input)."""

from __future__ import annotations

import io
import shutil
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import polars as pl
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from av2_sample import SCENARIO_ID, sample_dir

from ftgn.errors import CsvFormatError, InputError, ScenarioFormatError
from ftgn.pipeline.av1.sequence import read_sequence
from ftgn.pipeline.av2.scenario import read_scenario
from ftgn.pipeline.config import CacheConfig, SceneConfig, av2_scene_config
from ftgn.pipeline.format_registry import InputFormat, get_format
from ftgn.pipeline.maps import MapStore
from ftgn.pipeline.records import RawSequence


@dataclass(frozen=True)
class Case:
    """One raw folder of one format, and what the suite needs to know about the format."""

    name: str
    format: str
    raw: Path
    maps: Path | None
    scene: SceneConfig
    read_raw: Callable[[Path, str, SceneConfig], RawSequence]
    format_error: type[InputError]
    """The format's error for a file that does not match its table schema."""
    add_input: Callable[[Path, str, bytes], Path]
    """(raw root, name, content) → path of a new train input with that content (layout kept)."""
    drop_column: Callable[[bytes], bytes]
    """A good input's bytes → the same table without a required column."""
    poison_x: Callable[[bytes, int], bytes]
    """(a good input's bytes, table index i) → the same table with a non-finite x in row i."""

    @property
    def fmt(self) -> InputFormat:
        return get_format(self.format)

    @property
    def cache_config(self) -> CacheConfig:
        return CacheConfig(format=self.format, scene=self.scene)

    def city_maps(self) -> MapStore:
        return self.fmt.open_maps(self.fmt.map_files(self.maps))

    def inputs(self) -> list[tuple[str, Path]]:
        found = self.fmt.discover(self.raw, None)
        return [(split, p) for split, files in sorted(found.items()) for p in files]


# ----------------------------------------------------------------------------- the cases


def _av1_add(raw: Path, name: str, data: bytes) -> Path:
    path = raw / "train" / "data" / f"{name}.csv"
    path.write_bytes(data)
    return path


def _av1_drop(data: bytes) -> bytes:
    return pl.read_csv(io.BytesIO(data)).drop("X").write_csv().encode()


def _av1_poison(data: bytes, i: int) -> bytes:
    df = pl.read_csv(io.BytesIO(data))
    x = df["X"].to_numpy().copy()
    x[i] = np.inf
    return df.with_columns(pl.Series("X", x)).write_csv().encode()


def _av2_add(raw: Path, name: str, data: bytes) -> Path:
    folder = raw / "train" / name
    folder.mkdir(parents=True)
    good = next((raw / "train").glob("*/log_map_archive_*.json"))
    shutil.copyfile(good, folder / f"log_map_archive_{name}.json")
    path = folder / f"scenario_{name}.parquet"
    path.write_bytes(data)
    return path


def _av2_drop(data: bytes) -> bytes:
    out = io.BytesIO()
    pq.write_table(pq.read_table(io.BytesIO(data)).drop_columns(["position_x"]), out)
    return out.getvalue()


def _av2_poison(data: bytes, i: int) -> bytes:
    table = pq.read_table(io.BytesIO(data))
    x = table["position_x"].to_numpy().copy()
    x[i] = np.inf
    out = io.BytesIO()
    k = table.schema.get_field_index("position_x")
    pq.write_table(table.set_column(k, "position_x", pa.array(x)), out)
    return out.getvalue()


def _copy_av2_sample(src: Path, raw: Path) -> None:
    for split in ("train", "val"):
        dst = raw / split / SCENARIO_ID
        dst.mkdir(parents=True)
        for f in src.iterdir():
            shutil.copyfile(f, dst / f.name)  # plain copies: the shared files are read-only


def make_case(name: str, request: pytest.FixtureRequest, root: Path) -> Case:
    if name == "av1-tiny":
        raw = root / "raw"
        shutil.copytree(request.getfixturevalue("tiny_root"), raw)
        return Case(name, "av1", raw, raw / "map_files", SceneConfig(), read_sequence,
                    CsvFormatError, _av1_add, _av1_drop, _av1_poison)  # fmt: skip
    if name == "av1-synth":
        raw = request.getfixturevalue("synth_raw")  # shared by the session: never modified
        return Case(name, "av1", raw, raw / "map_files", SceneConfig(), read_sequence,
                    CsvFormatError, _av1_add, _av1_drop, _av1_poison)  # fmt: skip
    src = sample_dir(request.getfixturevalue("shared_data"))
    raw = root / "raw"
    _copy_av2_sample(src, raw)
    return Case(name, "av2", raw, None, av2_scene_config(), read_scenario, ScenarioFormatError,
                _av2_add, _av2_drop, _av2_poison)  # fmt: skip
