"""Shared fixtures: the tiny committed fixtures and the real samples in ../shared/data."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from ftgn.pipeline.config import SceneConfig

TESTS = Path(__file__).parent
TINY = TESTS / "data" / "av1_tiny"
SHARED_DATA = TESTS.parent.parent / "shared" / "data"


@pytest.fixture(scope="session", autouse=True)
def _map_cache(tmp_path_factory: pytest.TempPathFactory) -> None:
    """Tests (and the processes they start) keep parsed maps in a scratch folder, never in the
    user's cache."""
    os.environ["FTGN_MAP_CACHE"] = str(tmp_path_factory.mktemp("map-cache"))


@pytest.fixture(scope="session")
def tiny_root() -> Path:
    return TINY


@pytest.fixture(scope="session")
def tiny_maps() -> Path:
    return TINY / "map_files"


@pytest.fixture(scope="session")
def scene_config() -> SceneConfig:
    return SceneConfig()


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """The real Argoverse samples next to the checkout (never copied into the repository)."""
    if not SHARED_DATA.is_dir():
        pytest.skip(
            f"real Argoverse samples not found at {SHARED_DATA} (see shared/data/README.md)"
        )
    return SHARED_DATA


@pytest.fixture(scope="session")
def synth_raw(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A small synthetic dataset in the Argoverse 1 release layout (shared by the session)."""
    from ftgn.pipeline.av1.synth import SynthConfig, write_dataset

    out = tmp_path_factory.mktemp("synth") / "raw"
    write_dataset(out, SynthConfig(scenes=40, seed=3))
    return out
