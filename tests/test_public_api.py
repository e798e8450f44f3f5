"""The public Python API: names importable from ``ftgn``, the README's example run as written, the
typed ``CacheSplit.config``, and ``CacheConfig(format=...)`` defaults from Python."""

from __future__ import annotations

import importlib
import json
import re
import subprocess
import sys
from pathlib import Path

import pytest
from av2_sample import copy_scenario, sample_dir

import ftgn
from ftgn.errors import CacheError, FtgnError
from ftgn.pipeline.cache.builder.driver import build_cache
from ftgn.pipeline.cache.read.split_reader import open_cache
from ftgn.pipeline.cache.store import manifest as mf
from ftgn.pipeline.config import (
    FORMAT_SCENE_FIELDS,
    INPUT_FORMATS,
    AugmentConfig,
    CacheConfig,
    SceneConfig,
    av2_scene_config,
    config_hash,
    format_scene_config,
)
from ftgn.pipeline.format_registry import get_format

README = Path(__file__).parent.parent / "docs" / "python-api.md"
SECTION = "# Use the shards from your own code"


def test_every_public_name_is_the_object_its_module_defines() -> None:
    assert len(ftgn.__all__) == len(set(ftgn.__all__)) > 30
    for name in ftgn.__all__:
        value = getattr(ftgn, name)
        if name in ftgn._LAZY:
            assert value is getattr(importlib.import_module(ftgn._LAZY[name]), name), name
        assert name in dir(ftgn)
    for name in ("open_cache", "ShardStream", "make_loader", "collate", "ModelConfig",
                 "build_model", "batch_metrics", "constant_velocity_metrics", "FtgnError"):  # fmt: skip
        assert name in ftgn.__all__, name
    assert all(issubclass(getattr(ftgn, n), FtgnError) for n in ftgn.__all__ if n.endswith("Error"))
    with pytest.raises(AttributeError, match="no attribute 'open_cach'"):
        _ = ftgn.open_cach


def test_import_ftgn_is_cheap_and_the_pipeline_needs_no_torch() -> None:
    probe = (
        "import sys, ftgn; first = sorted(m for m in ('torch', 'numpy', 'zarr') if m in sys.modules)\n"
        "from ftgn import open_cache, build_cache, CacheConfig\n"
        "print(first, 'torch' in sys.modules)"
    )
    res = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    assert res.stdout.split() == ["[]", "False"]


def readme_example() -> str:
    """The first python block of the docs' page on using the shards from your own code."""
    text = README.read_text()
    assert SECTION in text, f"{README} has no section {SECTION!r}"
    body = text.split(SECTION, 1)[1].split("\n## ", 1)[0]
    blocks: list[str] = re.findall(r"```python\n(.*?)```", body, flags=re.S)
    assert blocks, "the section has no python block"
    return blocks[0]


@pytest.fixture(scope="module")
def demo_dir(synth_raw: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A folder holding ``demo/cache`` as ``make demo`` lays it out (smaller)."""
    base = tmp_path_factory.mktemp("readme")
    build_cache(synth_raw, synth_raw / "map_files", base / "demo" / "cache", workers=1,
                config=CacheConfig(scenes_per_shard=8, augment=AugmentConfig(variants=2)))  # fmt: skip
    return base


def test_the_readme_example_runs_as_written(demo_dir: Path) -> None:
    (demo_dir / "example.py").write_text(readme_example())
    res = subprocess.run(
        [sys.executable, "example.py"], cwd=demo_dir, capture_output=True, text=True, timeout=600
    )
    assert res.returncode == 0, res.stderr[-4000:]
    lines = res.stdout.splitlines()
    train = open_cache(demo_dir / "demo" / "cache", "train")
    batches = -(-len(train) // 8)
    assert lines[0] == f"epoch 0: {batches - 2} of {batches} batches left after resuming"
    assert [line.split()[0] for line in lines[1:]] == ["mine", "FTGN", "constant"]
    assert "minFDE" in lines[1] and "brier-minFDE" in lines[2] and "minFDE" in lines[3]


# ----------------------------------------------------------------------------- typed config


def test_cache_split_config_is_the_config_it_was_built_with(demo_dir: Path) -> None:
    split = open_cache(demo_dir / "demo" / "cache", "val")
    assert split.config == CacheConfig(scenes_per_shard=8, augment=AugmentConfig(variants=2))
    assert split.num_variants == 2 and split.config.scene.future_steps == 30


def test_a_manifest_config_that_is_not_a_cache_config_is_a_cache_error(
    demo_dir: Path, tmp_path: Path
) -> None:
    version = Path(mf.resolve_version(demo_dir / "demo" / "cache"))
    manifest = json.loads((version / mf.MANIFEST).read_text())
    manifest["config"]["scene"]["warp_factor"] = 9
    with pytest.raises(CacheError, match="warp_factor") as err:
        ftgn.CacheSplit(version, manifest, "val")
    assert err.value.field == "config"


def test_cache_config_takes_the_scene_defaults_of_its_format() -> None:
    assert tuple(FORMAT_SCENE_FIELDS) == INPUT_FORMATS  # every format has its defaults, once
    for name in INPUT_FORMATS:
        assert CacheConfig(format=name).scene == format_scene_config(name)
        assert format_scene_config(name) == get_format(name).default_scene_config()
    assert CacheConfig(format="av2").scene == av2_scene_config()
    # An explicit scene config is kept, even one equal to another format's defaults.
    assert CacheConfig(format="av2", scene=SceneConfig()).scene == SceneConfig()
    mine = SceneConfig(edge_distance_m=2.5)
    assert CacheConfig(format="av2", scene=mine).scene is mine


def test_av1_configs_hash_as_before() -> None:
    """The config part of every existing AV1 version id is unchanged (hashes taken on main
    before the format defaults moved into CacheConfig)."""
    assert config_hash(CacheConfig()) == (
        "93370d1dec18c312975dc64e34f525b13ddbff1eb45a6734a29369ca7615d058"
    )
    assert config_hash(CacheConfig(scenes_per_shard=8, augment=AugmentConfig(variants=2))) == (
        "c404c24b8c087c6b2e0742613c4097e90309d146eb18b74a3ee09d2307951b20"
    )
    assert config_hash(CacheConfig(scene=SceneConfig(edge_distance_m=2.5))) == (
        "0919e0ff7224f85db0c4f7456db7b8977f70197cb3a1054e45103fecc47c9113"
    )


def test_an_av2_build_from_python_quarantines_nothing(shared_data: Path, tmp_path: Path) -> None:
    copy_scenario(sample_dir(shared_data), tmp_path / "raw" / "val")
    report = ftgn.build_cache(tmp_path / "raw", None, tmp_path / "cache",
                              config=ftgn.CacheConfig(format="av2"))  # fmt: skip
    assert report.quarantined == [] and report.scenes == 1
    split = ftgn.open_cache(tmp_path / "cache", "val")
    assert split.config.scene.obs_steps == 50 and split.scene(0).future_xy.shape == (60, 2)


def test_one_version_string() -> None:
    """pyproject's version is ``ftgn.__version__`` (``dynamic``): the installed metadata agrees."""
    from importlib.metadata import version

    assert version("ftgn") == ftgn.__version__
    citation = (Path(__file__).parents[1] / "CITATION.cff").read_text()
    assert f"\nversion: {ftgn.__version__}\n" in citation
