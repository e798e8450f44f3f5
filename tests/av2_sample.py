"""The real Argoverse 2 sample in ../shared/data/av2, for the AV2 test modules.

One scenario of 58 tracks x 110 steps in austin, and its 71-lane local map. It is read in place
or copied into tmp folders, never into the repository. Argoverse data: CC BY-NC-SA 4.0, Argo AI.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

SCENARIO_ID = "0a1e6f0a-1817-4a98-b02e-db8c9327d151"
FOCAL = "138951"
"""The scenario's focal track id."""


def sample_dir(shared_data: Path) -> Path:
    """The sample's folder; the test is skipped where it is absent."""
    d = shared_data / "av2" / SCENARIO_ID
    if not d.is_dir():
        pytest.skip(f"the AV2 sample is not at {d} (see shared/data/README.md)")
    return d


def copy_scenario(src: Path, split_dir: Path, scenario_id: str = SCENARIO_ID) -> Path:
    """Copy the sample's two files (not their read-only modes) to ``split_dir/<id>/``; returns
    the scenario parquet."""
    dst = split_dir / scenario_id
    dst.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(
        src / f"scenario_{SCENARIO_ID}.parquet", dst / f"scenario_{scenario_id}.parquet"
    )
    shutil.copyfile(
        src / f"log_map_archive_{SCENARIO_ID}.json", dst / f"log_map_archive_{scenario_id}.json"
    )
    return dst / f"scenario_{scenario_id}.parquet"
