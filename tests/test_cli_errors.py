"""Every command of both tools, given bad arguments and bad inputs, fails the same way: exactly one
line ``error: ...`` (on stderr, and nothing else there), the exit code of the one rule (2: the
command line is wrong, 1: the data or the environment is), and never a traceback.

The table runs in-process with Typer's ``CliRunner``; the small caches and the checkpoint it needs
are built once for the module. Cases that need the real Argoverse 2 sample skip without it.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import cast

import pytest
import torch
from av2_sample import copy_scenario, sample_dir
from typer.main import get_command
from typer.testing import CliRunner, Result

from ftgn.cli.ftgn import app as ftgn_app
from ftgn.cli.prep import app as prep_app
from ftgn.modeling.model import ModelConfig
from ftgn.modeling.train import TrainConfig, train
from ftgn.pipeline.av1.synth import SynthConfig, write_dataset
from ftgn.pipeline.cache.builder.driver import build_cache
from ftgn.pipeline.cache.read.split_reader import open_cache
from ftgn.pipeline.config import CacheConfig, av2_scene_config

USAGE, DATA = 2, 1
APPS = {"ftgn-prep": prep_app, "ftgn": ftgn_app}


@pytest.fixture(scope="module")
def world(tmp_path_factory: pytest.TempPathFactory) -> dict[str, str]:
    """A raw synth, its cache, a one-step checkpoint, and the bad things to point commands at."""
    base = tmp_path_factory.mktemp("cli_errors")
    raw = base / "raw"
    write_dataset(raw, SynthConfig(scenes=12, seed=11))
    cache = base / "cache"
    build_cache(raw, raw / "map_files", cache, config=CacheConfig(scenes_per_shard=8))
    run = base / "run"
    train(cache_root=cache, split="train", val_split=None, run_dir=run,
          model_config=ModelConfig(hidden=16),
          train_config=TrainConfig(batch_size=4, max_steps=1, num_workers=0, threads=1))  # fmt: skip
    runs = base / "runs"  # a folder of runs that `ablate --out` would write into
    (runs / "row-1").mkdir(parents=True)
    shutil.copy(run / "last.pt", runs / "row-1" / "last.pt")
    (base / "junk.pt").write_bytes(bytes(range(256)) * 8)
    (base / "empty.pt").write_bytes(b"")
    torch.save({"weights": torch.zeros(3)}, base / "foreign.pt")
    (base / "notes.txt").write_text("not what any command wants\n")
    (base / "bad.json").write_text("{not json")
    foreign = base / "foreign" / "v-0000000000000000"  # a version folder of someone else's
    foreign.mkdir(parents=True)
    (foreign / "manifest.json").write_text(json.dumps({"format": "something else"}))
    (base / "empty").mkdir()
    (base / "old_run").mkdir()  # a run folder of before per-step hashes: config.json alone
    shutil.copy(run / "config.json", base / "old_run" / "config.json")
    (base / "bad.csv").write_bytes(b"\x00\xff garbage \x01")
    version = open_cache(cache, "train").root
    return {
        "raw": str(raw), "maps": str(raw / "map_files"), "cache": str(cache),
        "version": str(version), "ckpt": str(run / "last.pt"), "run": str(run),
        "runs": str(runs), "junk": str(base / "junk.pt"), "empty_ckpt": str(base / "empty.pt"),
        "foreign_ckpt": str(base / "foreign.pt"), "file": str(base / "notes.txt"),
        "bad_json": str(base / "bad.json"), "foreign": str(foreign),
        "foreign_root": str(foreign.parent), "empty": str(base / "empty"),
        "missing": str(base / "no-such-thing"), "bad_csv": str(base / "bad.csv"),
        "csv": str(sorted((raw / "train" / "data").glob("*.csv"))[0]),
        "old_run": str(base / "old_run"),
    }  # fmt: skip


@pytest.fixture(scope="module")
def av2_cache(shared_data: Path, tmp_path_factory: pytest.TempPathFactory) -> str:
    """The real Argoverse 2 sample as a one-scene train and val cache."""
    src = sample_dir(shared_data)
    base = tmp_path_factory.mktemp("cli_errors_av2")
    for split in ("train", "val", "test"):
        copy_scenario(src, base / "raw" / split)
    build_cache(base / "raw", None, base / "cache",
                config=CacheConfig(format="av2", scene=av2_scene_config()))  # fmt: skip
    return str(base / "cache")


def run_cli(tool: str, args: list[str]) -> Result:
    return CliRunner().invoke(APPS[tool], args)


def assert_one_error_line(result: Result, code: int) -> None:
    """One ``error:`` line, alone on stderr; the rule's exit code; no traceback, and no
    exception other than the exit itself (CliRunner would swallow a traceback)."""
    shown = result.output
    assert isinstance(result.exception, SystemExit), (result.exception, shown)
    assert "Traceback" not in shown, shown
    errors = [line for line in shown.splitlines() if line.startswith("error:")]
    assert len(errors) == 1, shown
    assert [line for line in result.stderr.splitlines() if line.strip()] == errors, shown
    assert result.exit_code == code, (result.exit_code, shown)


def case(tool: str, *args: str, code: int, id: str) -> pytest.ParameterSet:
    return pytest.param(tool, list(args), code, id=f"{tool} {id}")


P, F = "ftgn-prep", "ftgn"
CK = ("--checkpoint", "{ckpt}")
TRAIN = ("train", "--cache", "{cache}", "--out", "{tmp}/run", "--max-steps", "1", "--workers", "0")
BUILD = ("build-cache", "{raw}", "--maps", "{maps}")
# fmt: off
CASES = [
    # ftgn-prep synth: RAW is written
    case(P, "synth", code=USAGE, id="synth without RAW"),
    case(P, "synth", "{tmp}/new", "--scenes", "-1", code=USAGE, id="synth negative scenes"),
    case(P, "synth", "{tmp}/new", "--seed", "-1", code=USAGE, id="synth negative seed"),
    case(P, "synth", "{file}", "--scenes", "3", code=USAGE, id="synth into a file"),
    case(P, "synth", "{raw}", "--scenes", "5", "--seed", "4", code=USAGE, id="synth into another synth"),
    case(P, "synth", "{tmp}/new", "--format", "av3", code=USAGE, id="synth unknown format"),
    case(P, "synth", "{raw}", "--format", "av2", "--scenes", "3", code=USAGE, id="synth av2 into an av1 synth"),
    case(P, "synth", "{cache}", "--scenes", "3", code=USAGE, id="synth into a cache"),
    case(P, "synth", "{tmp}/new", "--profile", "huge", code=USAGE, id="synth unknown profile"),
    # ftgn-prep build-cache
    case(P, "build-cache", "{missing}", "--maps", "{maps}", "--cache", "{tmp}/c", code=USAGE, id="build-cache missing raw"),
    case(P, "build-cache", "{file}", "--cache", "{tmp}/c", code=USAGE, id="build-cache raw is a file"),
    case(P, "build-cache", "{cache}", "--cache", "{tmp}/c", code=USAGE, id="build-cache a cache as raw"),
    case(P, "build-cache", "{raw}", "--maps", "{missing}", "--cache", "{tmp}/c", code=USAGE, id="build-cache missing maps"),
    case(P, "build-cache", "{raw}", "--maps", "{file}", "--cache", "{tmp}/c", code=USAGE, id="build-cache maps is a file"),
    case(P, "build-cache", "{raw}", "--format", "av1", "--cache", "{tmp}/c", code=USAGE, id="build-cache av1 without maps"),
    case(P, *BUILD, code=USAGE, id="build-cache without --cache"),
    case(P, *BUILD, "--cache", "{file}", code=USAGE, id="build-cache cache is a file"),
    case(P, *BUILD, "--cache", "{raw}", code=USAGE, id="build-cache into a raw folder"),
    case(P, *BUILD, "--cache", "{version}", code=USAGE, id="build-cache into a version folder"),
    case(P, *BUILD, "--cache", "{tmp}/c", "--workers", "-1", code=USAGE, id="build-cache negative workers"),
    case(P, *BUILD, "--cache", "{tmp}/c", "--scenes-per-shard", "0", code=USAGE, id="build-cache zero scenes per shard"),
    case(P, *BUILD, "--cache", "{tmp}/c", "--augment-variants", "-1", code=USAGE, id="build-cache negative variants"),
    case(P, *BUILD, "--cache", "{tmp}/c", "--split", "nope", code=USAGE, id="build-cache unknown split"),
    case(P, *BUILD, "--cache", "{tmp}/c", "--format", "av3", code=USAGE, id="build-cache unknown format"),
    case(P, *BUILD, "--cache", "{tmp}/c", "--config", "{missing}", code=USAGE, id="build-cache missing config"),
    case(P, *BUILD, "--cache", "{tmp}/c", "--config", "{bad_json}", code=USAGE, id="build-cache config not JSON"),
    case(P, *BUILD, "--cache", "{tmp}/c", "--engine", "spark", code=USAGE, id="build-cache unknown engine"),
    case(P, *BUILD, "--cache", "{tmp}/c", "--bogus", code=USAGE, id="build-cache unknown option"),
    # ftgn-prep inspect
    case(P, "inspect", "{missing}", code=USAGE, id="inspect missing file"),
    case(P, "inspect", "{raw}", code=USAGE, id="inspect a folder"),
    case(P, "inspect", "{bad_csv}", code=DATA, id="inspect a bad csv"),
    case(P, "inspect", "{csv}", "--split", "nope", code=USAGE, id="inspect unknown split"),
    case(P, "inspect", "{csv}", "--maps", "{missing}", code=USAGE, id="inspect missing maps"),
    case(P, "inspect", "{csv}", "--t", "-1", code=USAGE, id="inspect negative t"),
    # ftgn-prep stats / verify / versions: --cache ROOT
    *(
        c
        for cmd in ("stats", "verify", "versions")
        for c in (
            case(P, cmd, code=USAGE, id=f"{cmd} without --cache"),
            case(P, cmd, "--cache", "{missing}", code=USAGE, id=f"{cmd} missing cache"),
            case(P, cmd, "--cache", "{file}", code=USAGE, id=f"{cmd} a file as cache"),
            case(P, cmd, "--cache", "{raw}", code=USAGE, id=f"{cmd} a raw folder as cache"),
            case(P, cmd, "--cache", "{empty}", code=USAGE, id=f"{cmd} an empty folder as cache"),
            case(P, cmd, "--cache", "{foreign}" if cmd != "versions" else "{foreign_root}",
                 code=DATA, id=f"{cmd} a foreign manifest"),
        )
    ),
    case(P, "stats", "--cache", "{cache}", "{cache}", code=USAGE, id="stats cache given twice"),
    # ftgn-prep index / view / diff (dataset versions and views)
    case(P, "index", code=USAGE, id="index without --cache"),
    case(P, "index", "--cache", "{missing}", code=USAGE, id="index missing cache"),
    case(P, "index", "--cache", "{raw}", code=USAGE, id="index a raw folder as cache"),
    case(P, "index", "--cache", "{foreign}", code=DATA, id="index a foreign manifest"),
    case(P, "index", "--cache", "{cache}", "--raw", "{missing}", code=USAGE, id="index missing raw"),
    case(P, "index", "--cache", "{cache}", "--threads", "-1", code=USAGE, id="index negative threads"),
    case(P, "view", "--cache", "{cache}", code=USAGE, id="view without --name"),
    case(P, "view", "--cache", "{missing}", "--name", "v", "--first", "2", code=USAGE, id="view missing cache"),
    case(P, "view", "--cache", "{raw}", "--name", "v", "--first", "2", code=USAGE, id="view a raw folder as cache"),
    case(P, "view", "--cache", "{cache}", "--name", "../v", "--first", "2", code=USAGE, id="view a bad name"),
    case(P, "view", "--cache", "{cache}", "--name", "v", "--first", "-1", code=USAGE, id="view negative first"),
    case(P, "view", "--cache", "{cache}", "--name", "v", "--sample", "1.5", code=USAGE, id="view sample above one"),
    case(P, "view", "--cache", "{cache}", "--name", "v", "--where", "no_such_column > 1", code=USAGE, id="view where on an unknown column"),
    case(P, "view", "--cache", "{cache}", "--name", "v", "--split", "nope", code=USAGE, id="view unknown split"),
    case(P, "diff", "--cache", "{cache}", code=USAGE, id="diff without versions"),
    case(P, "diff", "--cache", "{missing}", "a", "b", code=USAGE, id="diff missing cache"),
    case(P, "diff", "--cache", "{cache}", "v-nope", "v-nada", code=USAGE, id="diff unknown versions"),
    # ftgn-prep render
    case(P, "render", "--cache", "{cache}", code=USAGE, id="render without --scene"),
    case(P, "render", "--cache", "{missing}", "--scene", "0", code=USAGE, id="render missing cache"),
    case(P, "render", "--cache", "{raw}", "--scene", "0", code=USAGE, id="render a raw folder as cache"),
    case(P, "render", "--cache", "{foreign}", "--scene", "0", code=DATA, id="render a foreign manifest"),
    case(P, "render", "--cache", "{cache}", "--scene", "no-such-scene", code=USAGE, id="render unknown scene"),
    case(P, "render", "--cache", "{cache}", "--scene", "0", "--split", "nope", code=USAGE, id="render unknown split"),
    case(P, "render", "--cache", "{cache}", "--scene", "0", "--t", "-1", code=USAGE, id="render negative t"),
    case(P, "render", "--cache", "{cache}", "--scene", "0", "--variant", "-1", code=USAGE, id="render negative variant"),
    case(P, "render", "--cache", "{cache}", "--scene", "0", "--variant", "3", code=USAGE, id="render variant not cached"),
    # ftgn-prep explore
    case(P, "explore", "--cache", "{cache}", code=USAGE, id="explore without --scene"),
    case(P, "explore", "--cache", "{missing}", "--scene", "0", code=USAGE, id="explore missing cache"),
    case(P, "explore", "--cache", "{foreign}", "--scene", "0", code=DATA, id="explore a foreign manifest"),
    case(P, "explore", "--cache", "{cache}", "--scene", "no-such-scene", code=USAGE, id="explore unknown scene"),
    case(P, "explore", "--cache", "{cache}", "--scene", "0", "--step-frames", "0", code=USAGE, id="explore zero step frames"),
    # ftgn train
    case(F, "train", "--out", "{tmp}/run", code=USAGE, id="train without --cache"),
    case(F, "train", "--cache", "{cache}", code=USAGE, id="train without --out"),
    case(F, "train", "--cache", "{missing}", "--out", "{tmp}/run", code=USAGE, id="train missing cache"),
    case(F, "train", "--cache", "{file}", "--out", "{tmp}/run", code=USAGE, id="train a file as cache"),
    case(F, "train", "--cache", "{raw}", "--out", "{tmp}/run", code=USAGE, id="train a raw folder as cache"),
    case(F, "train", "--cache", "{foreign}", "--out", "{tmp}/run", code=DATA, id="train a foreign manifest"),
    case(F, "train", "--cache", "{cache}", "--out", "{file}", "--max-steps", "1", code=USAGE, id="train out is a file"),
    case(F, "train", "--cache", "{cache}", "--out", "{run}", "--max-steps", "1", code=USAGE, id="train over an existing run"),
    case(F, *TRAIN, "--workers", "-1", code=USAGE, id="train negative workers"),
    case(F, *TRAIN, "--epochs", "0", code=USAGE, id="train zero epochs"),
    case(F, *TRAIN, "--batch-size", "0", code=USAGE, id="train zero batch size"),
    case(F, *TRAIN, "--lr", "-1", code=USAGE, id="train negative lr"),
    case(F, *TRAIN, "--hidden", "-8", code=USAGE, id="train negative hidden"),
    case(F, *TRAIN, "--init-from", "{missing}", code=USAGE, id="train init-from missing file"),
    case(F, *TRAIN, "--init-from", "{junk}", code=DATA, id="train init-from random bytes"),
    case(F, *TRAIN, "--init-from", "{empty_ckpt}", code=DATA, id="train init-from empty file"),
    case(F, *TRAIN, "--init-from", "{foreign_ckpt}", code=DATA, id="train init-from a foreign file"),
    case(F, *TRAIN, "--init-from", "{ckpt}", code=DATA, id="train init-from another width"),
    case(F, *TRAIN, "--hidden", "16", "--init-from", "{ckpt}", "--init-modules", "decoder", code=USAGE, id="train init-from unknown module"),
    case(F, *TRAIN, "--hidden", "16", "--init-from", "{ckpt}", "--init-modules", ",", code=USAGE, id="train init-from no modules"),
    case(F, *TRAIN, "--init-from", "{ckpt}", "--resume", "{ckpt}", code=USAGE, id="train init-from with resume"),
    case(F, *TRAIN, "--threads", "-1", code=USAGE, id="train negative threads"),
    case(F, *TRAIN, "--nproc", "0", code=USAGE, id="train zero nproc"),
    case(F, *TRAIN, "--max-steps", "-1", code=USAGE, id="train negative max steps"),
    case(F, *TRAIN, "--max-minutes", "-1", code=USAGE, id="train negative max minutes"),
    case(F, *TRAIN, "--val-every", "0", code=USAGE, id="train zero val every"),
    case(F, *TRAIN, "--val-max-scenes", "-1", code=USAGE, id="train negative val max scenes"),
    case(F, *TRAIN, "--row", "9", code=USAGE, id="train unknown row"),
    case(F, *TRAIN, "--precision", "fp16", code=USAGE, id="train unknown precision"),
    case(F, *TRAIN, "--split", "nope", code=USAGE, id="train unknown split"),
    case(F, *TRAIN, "--val-split", "nope", code=USAGE, id="train unknown val split"),
    case(F, *TRAIN, "--config", "{missing}", code=USAGE, id="train missing config"),
    case(F, *TRAIN, "--config", "{bad_json}", code=USAGE, id="train config not JSON"),
    case(F, *TRAIN, "--resume", "{missing}", code=USAGE, id="train resume missing checkpoint"),
    case(F, *TRAIN, "--resume", "{junk}", code=DATA, id="train resume random bytes"),
    case(F, *TRAIN, "--resume", "{empty_ckpt}", code=DATA, id="train resume empty checkpoint"),
    case(F, *TRAIN, "--resume", "{foreign_ckpt}", code=DATA, id="train resume foreign checkpoint"),
    # ftgn eval
    case(F, "eval", "--cache", "{cache}", code=USAGE, id="eval without --checkpoint"),
    case(F, "eval", "--checkpoint", "{missing}", "--cache", "{cache}", code=USAGE, id="eval missing checkpoint"),
    case(F, "eval", "--checkpoint", "{raw}", "--cache", "{cache}", code=USAGE, id="eval a folder as checkpoint"),
    case(F, "eval", "--checkpoint", "{junk}", "--cache", "{cache}", code=DATA, id="eval random-bytes checkpoint"),
    case(F, "eval", "--checkpoint", "{empty_ckpt}", "--cache", "{cache}", code=DATA, id="eval empty checkpoint"),
    case(F, "eval", "--checkpoint", "{foreign_ckpt}", "--cache", "{cache}", code=DATA, id="eval foreign checkpoint"),
    case(F, "eval", *CK, "--cache", "{missing}", code=USAGE, id="eval missing cache"),
    case(F, "eval", *CK, "--cache", "{raw}", code=USAGE, id="eval a raw folder as cache"),
    case(F, "eval", *CK, "--cache", "{foreign}", code=DATA, id="eval a foreign manifest"),
    case(F, "eval", *CK, "--cache", "{cache}", "--split", "test", code=USAGE, id="eval the test split"),
    case(F, "eval", *CK, "--cache", "{cache}", "--split", "nope", code=USAGE, id="eval unknown split"),
    case(F, "eval", *CK, "--cache", "{cache}", "--max-scenes", "-1", code=USAGE, id="eval negative max scenes"),
    case(F, "eval", *CK, "--cache", "{cache}", "--batch-size", "0", code=USAGE, id="eval zero batch size"),
    case(F, "eval", *CK, "--cache", "{cache}", "--report", "{file}", code=USAGE, id="eval a file as report folder"),
    case(F, "eval", *CK, "--cache", "{cache}", "--report", "{raw}", code=USAGE, id="eval report into a folder of other files"),
    case(F, "eval", *CK, "--cache", "{cache}", "--compare", "{missing}", code=USAGE, id="eval missing compare checkpoint"),
    case(F, "eval", *CK, "--cache", "{cache}", "--compare", "{junk}", code=DATA, id="eval random-bytes compare checkpoint"),
    case(F, "eval", *CK, "--cache", "{cache}", "--report", "{missing}", "--worst", "-1", code=USAGE, id="eval negative worst"),
    # ftgn predict
    case(F, "predict", *CK, "--cache", "{av2}", "--out", "{tmp}/p.h5", code=USAGE, id="predict an AV2 cache to h5"),
    case(F, "predict", *CK, "--cache", "{cache}", "--out", "{tmp}/p.parquet", code=USAGE, id="predict an AV1 cache to parquet"),
    case(F, "predict", *CK, "--cache", "{cache}", "--out", "{tmp}/p.h5", "--format", "av3", code=USAGE, id="predict unknown format"),
    case(F, "predict", *CK, "--cache", "{cache}", "--out", "{tmp}/p.parquet", "--format", "av2", code=USAGE, id="predict av2 with 30-step model"),
    case(F, "predict", *CK, "--cache", "{cache}", "--out", "{tmp}/p.csv", code=USAGE, id="predict not an h5"),
    case(F, "predict", *CK, "--cache", "{missing}", "--out", "{tmp}/p.h5", code=USAGE, id="predict missing cache"),
    case(F, "predict", *CK, "--cache", "{cache}", "--out", "{tmp}/p.h5", "--split", "nope", code=USAGE, id="predict unknown split"),
    case(F, "predict", *CK, "--cache", "{cache}", "--out", "{tmp}/p.h5", "--max-scenes", "-1", code=USAGE, id="predict negative max scenes"),
    case(F, "predict", "--checkpoint", "{junk}", "--cache", "{cache}", "--out", "{tmp}/p.h5", code=DATA, id="predict random-bytes checkpoint"),
    # ftgn render
    case(F, "render", *CK, "--cache", "{cache}", "--scene", "nope", "--out", "{tmp}/r.png", code=USAGE, id="render unknown scene"),
    case(F, "render", *CK, "--cache", "{cache}", "--scene", "0", "--out", "{tmp}/r.png", "--split", "nope", code=USAGE, id="render unknown split"),
    case(F, "render", "--checkpoint", "{missing}", "--cache", "{cache}", "--scene", "0", "--out", "{tmp}/r.png", code=USAGE, id="render missing checkpoint"),
    case(F, "render", "--checkpoint", "{empty_ckpt}", "--cache", "{cache}", "--scene", "0", "--out", "{tmp}/r.png", code=DATA, id="render empty checkpoint"),
    case(F, "render", *CK, "--cache", "{raw}", "--scene", "0", "--out", "{tmp}/r.png", code=USAGE, id="render a raw folder as cache"),
    # ftgn explore
    case(F, "explore", *CK, "--cache", "{cache}", "--scene", "nope", "--out", "{tmp}/e.html", code=USAGE, id="explore unknown scene"),
    case(F, "explore", "--checkpoint", "{empty_ckpt}", "--cache", "{cache}", "--scene", "0", "--out", "{tmp}/e.html", code=DATA, id="explore empty checkpoint"),
    case(F, "explore", *CK, "--cache", "{raw}", "--scene", "0", "--out", "{tmp}/e.html", code=USAGE, id="explore a raw folder as cache"),
    # ftgn ablate
    case(F, "ablate", "--cache", "{cache}", "--out", "{tmp}/a", "--rows", "9", code=USAGE, id="ablate unknown row"),
    case(F, "ablate", "--cache", "{cache}", "--out", "{tmp}/a", "--rows", "x", code=USAGE, id="ablate rows not numbers"),
    case(F, "ablate", "--cache", "{cache}", "--out", "{tmp}/a", "--workers", "-1", code=USAGE, id="ablate negative workers"),
    case(F, "ablate", "--cache", "{cache}", "--out", "{tmp}/a", "--val-max-scenes", "-1", code=USAGE, id="ablate negative val max scenes"),
    case(F, "ablate", "--cache", "{missing}", "--out", "{tmp}/a", code=USAGE, id="ablate missing cache"),
    case(F, "ablate", "--cache", "{raw}", "--out", "{tmp}/a", code=USAGE, id="ablate a raw folder as cache"),
    case(F, "ablate", "--cache", "{cache}", "--out", "{file}", code=USAGE, id="ablate out is a file"),
    case(F, "ablate", "--cache", "{cache}", "--out", "{runs}", "--rows", "1", "--max-steps", "1", "--workers", "0", "--hidden", "16", code=USAGE, id="ablate over existing runs"),
    # ftgn import-official
    case(F, "import-official", "{junk}", code=USAGE, id="import-official without --out"),
    case(F, "import-official", "{missing}", "--out", "{tmp}/o.pt", code=USAGE, id="import-official missing file"),
    case(F, "import-official", "{raw}", "--out", "{tmp}/o.pt", code=USAGE, id="import-official a folder"),
    case(F, "import-official", "{junk}", "--out", "{tmp}/o.pt", code=DATA, id="import-official random bytes"),
    case(F, "import-official", "{empty_ckpt}", "--out", "{tmp}/o.pt", code=DATA, id="import-official empty file"),
    case(F, "import-official", "{foreign_ckpt}", "--out", "{tmp}/o.pt", code=DATA, id="import-official foreign state dict"),
    case(F, "import-official", "{ckpt}", "--out", "{tmp}/o.pt", code=DATA, id="import-official an ftgn checkpoint"),
    case(F, "import-official", "{junk}", "--out", "{raw}", code=USAGE, id="import-official out is a folder"),
    case(F, "import-official", "{junk}", "--out", "{file}", code=USAGE, id="import-official out exists"),
    case(F, "import-official", "{junk}", "--out", "{tmp}/o.pt", "--row", "3", code=USAGE, id="import-official a regression row"),
    case(F, "import-official", "{junk}", "--out", "{tmp}/o.pt", "--row", "0", code=USAGE, id="import-official row 0"),
    case(F, "import-official", "{junk}", "--out", "{tmp}/o.pt", "--config", "{bad_json}", code=USAGE, id="import-official config not JSON"),
    # ftgn info
    case(F, "info", "--row", "9", code=USAGE, id="info unknown row"),
    case(F, "info", "--max-scenes", "-1", code=USAGE, id="info negative max scenes"),
    case(F, "info", "--cache", "{cache}", code=USAGE, id="info cache without checkpoint"),
    case(F, "info", "--config", "{missing}", code=USAGE, id="info missing config"),
    case(F, "info", "--config", "{bad_json}", code=USAGE, id="info config not JSON"),
    case(F, "info", "--checkpoint", "{missing}", code=USAGE, id="info missing checkpoint"),
    case(F, "info", "--checkpoint", "{junk}", code=DATA, id="info random-bytes checkpoint"),
    case(F, "info", "--checkpoint", "{empty_ckpt}", code=DATA, id="info empty checkpoint"),
    case(F, "info", *CK, "--cache", "{cache}", "--split", "nope", code=USAGE, id="info unknown split"),
    # ftgn repro RUN
    case(F, "repro", "{missing}", code=USAGE, id="repro missing run"),
    case(F, "repro", "{empty}", code=USAGE, id="repro folder without a run"),
    case(F, "repro", "{file}", code=USAGE, id="repro file for a run"),
    case(F, "repro", "{run}", "--steps", "0", code=USAGE, id="repro zero steps"),
    case(F, "repro", "{run}", "--steps", "9", code=USAGE, id="repro more steps than recorded"),
    case(F, "repro", "{old_run}", code=DATA, id="repro run without hashes"),
    case(F, "repro", "{run}", "--cache", "{missing}", code=USAGE, id="repro missing cache"),
    # ftgn plot RUN / ftgn runs DIR
    case(F, "plot", "{missing}", code=USAGE, id="plot missing run"),
    case(F, "plot", "{file}", code=USAGE, id="plot file for a run"),
    case(F, "plot", "{empty}", code=DATA, id="plot folder without metrics"),
    case(F, "runs", "{missing}", code=USAGE, id="runs missing folder"),
    case(F, "runs", "{file}", code=USAGE, id="runs file for a folder"),
    case(F, "runs", "{empty}", code=USAGE, id="runs folder without runs"),
    case(F, "train", "--cache", "{cache}", "--out", "{tmp}/r", "--checkpoint-every", "0", code=USAGE, id="train zero checkpoint interval"),
    # both tools
    case(F, "trian", code=USAGE, id="unknown command"),
    case(P, "build-cach", code=USAGE, id="unknown command"),
]
# fmt: on


@pytest.mark.parametrize(("tool", "args", "code"), CASES)
def test_bad_command_lines_fail_in_one_line(
    tool: str, args: list[str], code: int, world: dict[str, str], tmp_path: Path,
    request: pytest.FixtureRequest,
) -> None:  # fmt: skip
    paths = {**world, "tmp": str(tmp_path)}
    if any("{av2}" in a for a in args):
        paths["av2"] = request.getfixturevalue("av2_cache")
    before = {p: Path(p).stat().st_mtime_ns for p in (world["raw"], world["run"])}
    result = run_cli(tool, [a.format(**paths) for a in args])
    assert_one_error_line(result, code)
    # A refused command changed nothing it was pointed at.
    assert {p: Path(p).stat().st_mtime_ns for p in before} == before


def test_the_table_covers_every_command() -> None:
    values = (cast(tuple[str, list[str], int], c.values) for c in CASES)  # as case() makes them
    covered = {(tool, args[0]) for tool, args, _ in values}
    for tool, app in APPS.items():
        commands = set(get_command(app).commands)  # type: ignore[attr-defined]
        assert commands <= {c for t, c in covered if t == tool}, (tool, commands)
