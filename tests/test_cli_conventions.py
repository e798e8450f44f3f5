"""The command-line conventions of both tools (README, "Command-line conventions"): the one
vocabulary (the old spellings of 0.0 are gone: a usage error), every default in ``--help``,
``--workers`` with one meaning, runs and datasets never silently replaced or mixed, the resume
command, progress that works off a terminal, Ctrl-C, and failures in ftgn's own words."""

from __future__ import annotations

import inspect
import io
import json
import os
import re
import shlex
import signal
import subprocess
import sys
import time
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Annotated, Any, ClassVar, get_args, get_origin, get_type_hints

import pytest
import torch
from helpers import cache_files
from rich.console import Console
from typer.main import get_command
from typer.models import OptionInfo
from typer.testing import CliRunner, Result

import ftgn.cli.app as cli_app
import ftgn.cli.terminal as terminal
from ftgn.cli.ftgn import app as ftgn_app
from ftgn.cli.ftgn.trained import PlainReporter, RichReporter, make_reporter
from ftgn.cli.prep import app as prep_app
from ftgn.errors import CheckpointError, ConfigError, FtgnError
from ftgn.modeling.checkpoints import load_checkpoint
from ftgn.modeling.export import SequenceIdError, write_forecasting_h5
from ftgn.modeling.model import ModelConfig
from ftgn.modeling.progress import StepInfo
from ftgn.modeling.train import TrainConfig, train
from ftgn.pipeline import parallel
from ftgn.pipeline.av1.synth import SYNTH_RECORD, SynthConfig, write_dataset
from ftgn.pipeline.cache.builder.driver import build_cache
from ftgn.pipeline.cache.read.split_reader import open_cache
from ftgn.pipeline.config import CacheConfig, av2_scene_config

SMALL = ModelConfig(hidden=16)
TC = TrainConfig(batch_size=4, num_workers=0, threads=1, log_every=1, val_every=1, epochs=1)
APPS = {"ftgn-prep": prep_app, "ftgn": ftgn_app}


@pytest.fixture(scope="module")
def raw(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("conventions") / "raw"
    write_dataset(out, SynthConfig(scenes=14, seed=21))
    return out


@pytest.fixture(scope="module")
def cache(raw: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("conventions_cache")
    build_cache(raw, raw / "map_files", root, config=CacheConfig(scenes_per_shard=4))
    return root


@pytest.fixture(scope="module")
def ckpt(cache: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    run = tmp_path_factory.mktemp("conventions_run")
    train(cache_root=cache, split="train", val_split=None, run_dir=run, model_config=SMALL,
          train_config=TrainConfig(**{**TC.__dict__, "max_steps": 1}))  # fmt: skip
    return run / "last.pt"


def invoke(tool: str, args: Sequence[str | Path]) -> Result:
    return CliRunner().invoke(APPS[tool], [str(a) for a in args])


def stderr_lines(r: Result) -> list[str]:
    return [line for line in r.stderr.splitlines() if line.strip()]


# ----------------------------------------------------------------------------- one vocabulary


@pytest.mark.parametrize(
    ("tool", "old", "new", "old_word"),
    [
        ("ftgn-prep", ["stats", "{cache}"], ["stats", "--cache", "{cache}"], "positional ROOT"),
        ("ftgn-prep", ["stats", "--cache", "{cache}", "--plot", "{tmp}/h.png"],
         ["stats", "--cache", "{cache}", "--png", "{tmp}/h.png"], "--plot"),
        ("ftgn-prep", ["verify", "{cache}"], ["verify", "--cache", "{cache}"], "positional ROOT"),
        ("ftgn-prep", ["versions", "{cache}"], ["versions", "--cache", "{cache}"], "positional ROOT"),
        ("ftgn-prep", ["render", "{cache}", "--scene", "0", "--out", "{tmp}/s.png"],
         ["render", "--cache", "{cache}", "--scene", "0", "--out", "{tmp}/s.png"], "positional ROOT"),
        ("ftgn-prep", ["build-cache", "{raw}", "--maps", "{raw}/map_files", "--out", "{tmp}/c", "--workers", "0"],
         ["build-cache", "{raw}", "--maps", "{raw}/map_files", "--cache", "{tmp}/c", "--workers", "0"], "--out"),
        ("ftgn", ["info", "--checkpoint", "{ckpt}", "--cache", "{cache}", "--scenes", "2"],
         ["info", "--checkpoint", "{ckpt}", "--cache", "{cache}", "--max-scenes", "2"], "--scenes"),
    ],
    ids=["stats ROOT", "stats --plot", "verify ROOT", "versions ROOT", "render ROOT",
         "build-cache --out", "info --scenes"],
)  # fmt: skip
def test_old_spellings_are_usage_errors(
    tool: str, old: list[str], new: list[str], old_word: str, raw: Path, cache: Path, ckpt: Path,
    tmp_path: Path,
) -> None:  # fmt: skip
    """A 0.1 package keeps one spelling: the old one is Click's usage error (exit 2, naming
    what it did not expect), the new one works, and --help shows only the new one."""
    paths = {"raw": raw, "cache": cache, "ckpt": ckpt, "tmp": tmp_path}
    r_old = invoke(tool, [a.format(**paths) for a in old])
    assert r_old.exit_code == 2, r_old.output
    expected = "unexpected extra argument" if old_word == "positional ROOT" else "no such option"
    assert expected in r_old.stderr.lower(), r_old.stderr
    r_new = invoke(tool, [a.format(**paths) for a in new])
    assert r_new.exit_code == 0, r_new.output
    assert stderr_lines(r_new) == []
    help_text = invoke(tool, [new[0], "--help"]).output
    assert "--plot" not in help_text and "--scenes " not in help_text.replace("--max-scenes", "")
    assert "[root]" not in help_text.lower()  # not even in the usage line
    if new[0] == "build-cache":
        assert "--out " not in help_text


def test_every_default_shows_in_help() -> None:
    """Every visible option of every command is required or shows its default (a None default
    shows what it falls back to: ``ftgn train``'s recipe options show TrainConfig's values)."""
    for tool, app in APPS.items():
        for name, command in get_command(app).commands.items():  # type: ignore[attr-defined]
            for p in command.params:
                if p.param_type_name != "option" or p.hidden or p.required:
                    continue
                if p.is_flag and p.default is False:  # an off switch: nothing to show
                    continue
                if "Required." in (p.help or ""):  # kept optional for a hidden old spelling
                    assert p.opts == ["--cache"] and p.default is None, (tool, name, p.opts)
                    continue
                shown = isinstance(p.show_default, str) or (
                    p.show_default and p.default is not None
                )
                assert shown, (tool, name, p.opts)
    text = CliRunner().invoke(ftgn_app, ["train", "--help"], env={"COLUMNS": "200"}).output
    tc, mc = TrainConfig(), ModelConfig()
    for option, value in (("--epochs", tc.epochs), ("--batch-size", tc.batch_size),
                          ("--lr", tc.lr), ("--hidden", mc.hidden),
                          ("--workers", tc.num_workers)):  # fmt: skip
        row = next(line for line in text.splitlines() if f" {option} " in line)
        assert f"[default: ({value})]" in row, row


def test_negative_counts_are_refused_everywhere() -> None:
    """Every number option of both tools (counts, sizes, budgets, the seed) has a lower bound of
    0 or 1, so a negative value is a usage error before anything runs. Read from the commands'
    own annotations (``typer.Option(min=...)``)."""
    checked = set()
    for app in APPS.values():
        for command, callback in cli_app.command_functions(app).items():
            fn = inspect.unwrap(callback)
            for name, hint in get_type_hints(fn, include_extras=True).items():
                if get_origin(hint) is not Annotated:
                    continue
                base, *meta = get_args(hint)
                option = next((m for m in meta if isinstance(m, OptionInfo)), None)
                if option is not None and {int, float} & {base, *get_args(base)}:
                    assert option.min in (0, 1), (command, name)
                    checked.add((command, name))
    assert {("build-cache", "workers"), ("train", "workers"), ("ablate", "workers"),
            ("synth", "scenes"), ("info", "max_scenes"), ("eval", "max_scenes"),
            ("predict", "max_scenes"), ("render", "t")} <= checked  # fmt: skip
    assert len(checked) > 30


def test_versions_prints_whole_ids_at_80_columns(
    cache: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(
        terminal.console, "_width", 80
    )  # the width property's setter would outlive the test
    r = invoke("ftgn-prep", ["versions", "--cache", cache])
    assert r.exit_code == 0, r.output
    version = open_cache(cache, "train")
    name, code = Path(str(version.root)).name, version.manifest["code_version"]
    assert len(name) == len("v-") + 16
    assert any(line.startswith(f"* {name} ") and code in line for line in r.output.splitlines())
    assert "…" not in r.output
    assert max(len(line) for line in r.output.splitlines()) <= 80


# ----------------------------------------------------------------------------- --workers


class Opaque:
    """An object a weights-only load refuses."""


class RecordingPool(ThreadPoolExecutor):
    """Stands in for the process pool: records its size (threads run the same tasks)."""

    sizes: ClassVar[list[int]] = []

    def __init__(self, max_workers: int, mp_context: Any = None) -> None:
        RecordingPool.sizes.append(max_workers)
        super().__init__(max_workers=max_workers)


def test_workers_has_one_meaning(
    raw: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """build-cache --workers N: N processes, 0 = in the calling process; the bytes never change."""
    monkeypatch.setattr(parallel, "ProcessPoolExecutor", RecordingPool)
    built = {}
    for n in (0, 1, 2):
        RecordingPool.sizes = []
        r = invoke("ftgn-prep", ["build-cache", raw, "--maps", raw / "map_files", "--cache",
                                 tmp_path / str(n), "--workers", str(n), "--scenes-per-shard", "4"])  # fmt: skip
        assert r.exit_code == 0, r.output
        assert RecordingPool.sizes == ([] if n == 0 else [n]), (n, RecordingPool.sizes)
        built[n] = cache_files(tmp_path / str(n))
    assert built[0] == built[1] == built[2]


def test_ray_workers_mean_at_least_one_actor(monkeypatch: pytest.MonkeyPatch) -> None:
    from ftgn.cli.prep import build_cache as cmd

    asked: list[Any] = []
    monkeypatch.setattr(cmd, "get_runner", lambda engine, **kw: asked.append((engine, kw)))
    for workers, actors in ((None, 0), (0, 1), (3, 3)):  # 0 actors: one per cluster CPU
        asked.clear()
        cmd.workers_and_runner("ray", workers, None)
        assert asked == [("ray", {"address": None, "actors": actors})]


# ----------------------------------------------------------------------------- nothing lost


def test_train_never_replaces_a_run_silently(cache: Path, tmp_path: Path) -> None:
    """The rule lives in modeling/train.py, so the Python API is as safe as the CLI."""
    run = tmp_path / "run"
    tc = TrainConfig(**{**TC.__dict__, "max_steps": 3, "epochs": 3})
    first = train(cache_root=cache, split="train", val_split=None, run_dir=run,
                  model_config=SMALL, train_config=tc)  # fmt: skip
    saved = (run / "last.pt").read_bytes()
    (run / "epoch-000.pt").write_bytes(saved)  # as a finished run leaves one
    one = TrainConfig(**{**TC.__dict__, "max_steps": 1})
    with pytest.raises(ConfigError, match=r"holds a run already .*--resume .*--overwrite"):
        train(cache_root=cache, split="train", val_split=None, run_dir=run, model_config=SMALL,
              train_config=one)  # fmt: skip
    assert (run / "last.pt").read_bytes() == saved  # untouched
    resumed = train(cache_root=cache, split="train", val_split=None, run_dir=run,
                    model_config=SMALL, train_config=TrainConfig(**{**tc.__dict__, "max_steps": 4}),
                    resume=run / "last.pt")  # fmt: skip
    assert resumed.step == first.step + 1
    replaced = train(cache_root=cache, split="train", val_split=None, run_dir=run,
                     model_config=SMALL, train_config=one, overwrite=True)  # fmt: skip
    assert replaced.step == 1 and load_checkpoint(run / "last.pt")["step"] == 1
    assert not (run / "epoch-000.pt").exists()  # no stale file of the replaced run
    # The CLI passes the flag.
    args: list[str | Path] = ["train", "--cache", cache, "--out", run, "--hidden", "16",
                              "--max-steps", "1", "--workers", "0", "--val-split", ""]  # fmt: skip
    r = invoke("ftgn", args)
    assert r.exit_code == 2 and "holds a run already" in r.output
    assert invoke("ftgn", [*args, "--overwrite"]).exit_code == 0


def test_train_ends_with_the_real_resume_command(cache: Path, tmp_path: Path) -> None:
    run = tmp_path / "my run"  # a space: the command must quote it
    r = invoke("ftgn", ["train", "--cache", cache, "--out", run, "--hidden", "16", "--batch-size",
                        "4", "--max-steps", "2", "--workers", "0", "--val-split", ""])  # fmt: skip
    assert r.exit_code == 0, r.output
    assert "RUN" not in r.output
    lines = r.output.strip().splitlines()
    assert lines[-2].startswith("stopped at epoch 0, step 2") and "resume with:" in lines[-2]
    command = shlex.split(lines[-1])
    assert command[:2] == ["ftgn", "train"] and command[-2:] == ["--resume", str(run / "last.pt")]
    r = invoke("ftgn", [*command[1:], "--max-steps", "3"])  # the printed command, as printed
    assert r.exit_code == 0, r.output
    assert load_checkpoint(run / "last.pt")["step"] == 3


def test_synth_prints_a_summary_and_never_mixes_datasets(tmp_path: Path) -> None:
    out = tmp_path / "raw"
    r = invoke("ftgn-prep", ["synth", out, "--scenes", "6", "--seed", "2"])
    assert r.exit_code == 0, r.output
    assert "SynthSummary(" not in r.output and "wrote 6 sequences" in r.output
    for text in ("splits", "train 4", "val 1", "test_obs 1", "cities", "lanes", "CSV rows"):
        assert text in r.output, text
    record = json.loads((out / SYNTH_RECORD).read_text())
    assert record["config"]["seed"] == 2 and record["config"]["scenes"] == 6
    files = cache_files(out)
    # The same synth again: a no-op that says so.
    r = invoke("ftgn-prep", ["synth", out, "--scenes", "6", "--seed", "2"])
    assert r.exit_code == 0 and "unchanged" in r.output and "nothing written" in r.output
    assert cache_files(out) == files
    # Another synth into it: refused, nothing touched.
    r = invoke("ftgn-prep", ["synth", out, "--scenes", "6", "--seed", "3"])
    assert r.exit_code == 2 and "another synth (6 scenes, seed 2)" in r.output
    assert cache_files(out) == files
    # --overwrite replaces it: exactly what a fresh folder gets.
    r = invoke("ftgn-prep", ["synth", out, "--scenes", "5", "--seed", "3", "--overwrite"])
    assert r.exit_code == 0, r.output
    write_dataset(tmp_path / "fresh", SynthConfig(scenes=5, seed=3))
    assert cache_files(out) == cache_files(tmp_path / "fresh")
    # Files that are no synth's: refused by the library too.
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "notes.txt").write_text("mine")
    with pytest.raises(ConfigError, match="no synth record"):
        write_dataset(tmp_path / "other", SynthConfig(scenes=3))


# ----------------------------------------------------------------------------- progress


def test_train_progress_off_a_terminal_is_plain_lines(
    cache: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """CliRunner is no terminal, as nohup, a batch scheduler or CI is not: one plain line per
    interval with step, epoch, losses, scenes/s and ETA, and one per validation."""
    config = tmp_path / "c.json"
    config.write_text(json.dumps({"train": {"log_every": 1, "val_every": 1}}))
    args: list[str | Path] = ["train", "--cache", cache, "--hidden", "16", "--batch-size", "4",
                              "--max-steps", "3", "--workers", "0", "--config", config,
                              "--val-max-scenes", "2"]  # fmt: skip
    monkeypatch.setattr(terminal, "PLAIN_LOG_INTERVAL_S", 0.0)
    r = invoke("ftgn", [*args, "--out", tmp_path / "a"])
    assert r.exit_code == 0, r.output
    steps = [line for line in r.output.splitlines() if line.startswith("step ")]
    assert [s.split(" | ")[0] for s in steps] == [
        "step 1/3 (33%)",
        "step 2/3 (67%)",
        "step 3/3 (100%)",
    ]
    for line in steps:
        parts = line.split(" | ")
        assert parts[1] == "epoch 0" and "total " in parts[2] and parts[3].endswith("scenes/s")
        assert parts[4].startswith("ETA ") and parts[4] != "ETA ?"
    assert any(
        line.startswith("validation after epoch 0: minADE ") for line in r.output.splitlines()
    )
    assert "━" not in r.output  # no bar
    # A long interval: the first and the last line only.
    monkeypatch.setattr(terminal, "PLAIN_LOG_INTERVAL_S", 3600.0)
    r = invoke("ftgn", [*args, "--out", tmp_path / "b"])
    assert r.exit_code == 0, r.output
    steps = [line.split(" | ")[0] for line in r.output.splitlines() if line.startswith("step ")]
    assert steps == ["step 1/3 (33%)", "step 3/3 (100%)"]


def test_train_progress_on_a_terminal_is_a_rich_bar() -> None:
    out = io.StringIO()
    terminal = Console(file=out, force_terminal=True, width=120)
    reporter = make_reporter(terminal)
    assert isinstance(reporter, RichReporter)
    assert isinstance(make_reporter(Console(file=io.StringIO())), PlainReporter)
    reporter.on_start(10, 0)
    reporter.on_step(StepInfo(epoch=0, step=4, losses={"total": 1.5}, scenes_per_s=12.0,
                              progress=0.4))  # fmt: skip
    reporter.on_eval(0, {"minADE": 1.0, "minFDE": 2.0, "MR": 0.5, "brier-minFDE": 2.5})
    reporter.stop()
    text = out.getvalue()
    assert "━" in text and "4/10" in text and "epoch 0 | total 1.500 | 12 scenes/s" in text
    assert "validation after epoch 0" in text


def test_build_cache_progress_on_and_off_a_terminal(
    raw: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from ftgn.cli.prep import build_cache as cmd

    args: list[str | Path] = ["build-cache", raw, "--maps", raw / "map_files", "--workers", "0",
                              "--scenes-per-shard", "4"]  # fmt: skip
    monkeypatch.setattr(terminal, "PLAIN_LOG_INTERVAL_S", 0.0)
    r = invoke("ftgn-prep", [*args, "--cache", tmp_path / "plain"])
    assert r.exit_code == 0, r.output
    lines = [line for line in r.output.splitlines() if line.startswith("scenes ")]
    assert lines and lines[-1].startswith("scenes 14/14 (100%) | ")
    assert all(" scenes/s | ETA " in line for line in lines), lines
    assert not any("━" in line and "scenes" in line for line in r.output.splitlines())  # no bar
    out = io.StringIO()
    monkeypatch.setattr(cmd, "console", Console(file=out, force_terminal=True, width=120))
    r = invoke("ftgn-prep", [*args, "--cache", tmp_path / "rich"])
    assert r.exit_code == 0, r.output
    assert any("━" in line and "14/14" in line for line in out.getvalue().splitlines())


# ----------------------------------------------------------------------------- failures


@pytest.mark.parametrize(
    ("tool", "target", "args"),
    [("ftgn-prep", "ftgn.cli.prep.stats.cache_stats", ["stats", "--cache", "{cache}"]),
     ("ftgn", "ftgn.cli.ftgn.train.run_train", ["train", "--cache", "{cache}", "--out", "{tmp}/r"])],
    ids=["stats", "train"],
)  # fmt: skip
def test_ctrl_c_is_one_line_and_exit_130(
    tool: str, target: str, args: list[str], cache: Path, tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
) -> None:  # fmt: skip
    def interrupted(*a: object, **k: object) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr(target, interrupted)
    r = invoke(tool, [a.format(cache=cache, tmp=tmp_path) for a in args])
    assert r.exit_code == 130 and isinstance(r.exception, SystemExit)
    assert stderr_lines(r) == ["error: interrupted"] and "Traceback" not in r.output


@pytest.mark.slow  # the installed entry point in a subprocess, stopped by a real SIGINT
def test_ctrl_c_stops_a_real_training_in_one_line(cache: Path, tmp_path: Path) -> None:
    exe = Path(sys.executable).with_name("ftgn")
    cmd = [str(exe), "train", "--cache", str(cache), "--out", str(tmp_path / "run"), "--hidden",
           "16", "--batch-size", "2", "--epochs", "1000", "--workers", "0", "--val-split", ""]  # fmt: skip
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "COLUMNS": "200"},
                            # as a terminal delivers it, even where this test runs in the
                            # background (which starts children with SIGINT ignored)
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))  # fmt: skip
    assert proc.stdout is not None
    first = proc.stdout.readline()  # "training: step 0 of ..." once the loop is on its way
    assert first.startswith("training:"), first
    time.sleep(1.0)
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, (out, err)
    assert err.strip().startswith("error: interrupted at step") and "\n" not in err.strip(), err
    assert "Traceback" not in out + err


def test_a_bad_checkpoint_is_refused_in_ftgns_own_words(ckpt: Path, tmp_path: Path) -> None:
    """Never torch's advice to load with weights_only=False: unsafe for a file of unknown
    origin, and wrong for a corrupt one."""
    truncated = tmp_path / "truncated.pt"
    truncated.write_bytes(ckpt.read_bytes()[: ckpt.stat().st_size // 2])
    text = tmp_path / "text.pt"
    text.write_text('{"not": "a checkpoint"}')
    pickled = tmp_path / "object.pt"
    torch.save({"model": Opaque()}, pickled)
    for path in (truncated, text, pickled):
        with pytest.raises(CheckpointError) as info:
            load_checkpoint(path)
        message = str(info.value)
        assert message.startswith(f"{path}: not an ftgn checkpoint"), message
        assert "weights_only" not in message and "likely succeed" not in message, message
        r = invoke("ftgn", ["info", "--checkpoint", path])
        assert r.exit_code == 1 and stderr_lines(r) == [f"error: {message}"]


def test_predict_refuses_an_h5_for_an_av2_cache_by_name(
    ckpt: Path, shared_data: Path, tmp_path: Path
) -> None:
    """An AV2 cache's submission is the AV2 challenge parquet: ``--out *.h5`` is refused in one
    line naming the format, before any model runs; the h5 writer refuses UUID ids alike."""
    from av2_sample import SCENARIO_ID, copy_scenario, sample_dir

    copy_scenario(sample_dir(shared_data), tmp_path / "raw" / "val")
    build_cache(tmp_path / "raw", None, tmp_path / "av2",
                config=CacheConfig(format="av2", scene=av2_scene_config()))  # fmt: skip
    r = invoke("ftgn", ["predict", "--checkpoint", ckpt, "--cache", tmp_path / "av2", "--split",
                        "val", "--out", tmp_path / "p.h5"])  # fmt: skip
    assert r.exit_code == 2, r.output
    (line,) = stderr_lines(r)
    assert "Argoverse 2 challenge parquet" in line and "must end in .parquet" in line, line
    assert not (tmp_path / "p.h5").exists()
    # The writer itself refuses such an id alike, as an FtgnError that is still a ValueError.
    with pytest.raises(SequenceIdError, match="Argoverse 1 forecasting h5 stores integer"):
        write_forecasting_h5(tmp_path, {SCENARIO_ID: torch.zeros(6, 30, 2)})
    assert issubclass(SequenceIdError, FtgnError) and issubclass(SequenceIdError, ValueError)


def test_both_tools_print_their_version() -> None:
    import ftgn

    for name, app in (("ftgn", ftgn_app), ("ftgn-prep", prep_app)):
        r = CliRunner().invoke(app, ["--version"], prog_name=name)
        assert r.exit_code == 0 and r.output.strip() == f"{name} {ftgn.__version__}", r.output
    exe = Path(sys.executable).with_name("ftgn-prep")  # the installed script, as a user runs it
    out = subprocess.run([str(exe), "--version"], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == f"ftgn-prep {ftgn.__version__}"


def test_workers_zero_means_in_process_everywhere(tmp_path: Path) -> None:
    """Every command with --workers takes 0 (in this process); synth's files are the same bytes
    with 0 workers as with 2."""
    for app in APPS.values():
        for command, callback in cli_app.command_functions(app).items():
            hint = get_type_hints(inspect.unwrap(callback), include_extras=True).get("workers")
            if hint is None or get_origin(hint) is not Annotated:
                continue
            option = next(m for m in get_args(hint)[1:] if isinstance(m, OptionInfo))
            assert option.min == 0, command
    trees = {}
    for n in (0, 2):
        raw = tmp_path / f"w{n}"
        r = invoke("ftgn-prep", ["synth", raw, "--scenes", "6", "--seed", "1", "--workers", str(n)])
        assert r.exit_code == 0, r.output
        trees[n] = {p.relative_to(raw).as_posix(): p.read_bytes() for p in sorted(raw.rglob("*"))
                    if p.is_file() and p.name != "ftgn-synth.json"}  # fmt: skip
    assert trees[0] == trees[2] and len(trees[0]) > 6


def test_ftgn_help_imports_no_torch_and_lists_each_docstring() -> None:
    """``ftgn --help`` and ``--version`` import no torch and run nothing (the OpenMP sample
    included); each command's listed line opens its docstring."""
    probe = ("import sys; from ftgn.cli.ftgn import app\n"
             "try:\n    app(['--help'])\nexcept SystemExit:\n    pass\n"
             "print('torch' in sys.modules, 'OMP_WAIT_POLICY' in __import__('os').environ)")  # fmt: skip
    env = {k: v for k, v in os.environ.items() if k not in ("OMP_WAIT_POLICY", "KMP_BLOCKTIME")}
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True,
                         check=True, env={**env, "COLUMNS": "80"}).stdout  # fmt: skip
    assert out.strip().splitlines()[-1] == "False False", out
    from ftgn.cli.ftgn import COMMANDS
    from ftgn.cli.prep import COMMANDS as PREP_COMMANDS

    for name in COMMANDS:
        assert name in out
    for app, commands in ((ftgn_app, COMMANDS), (prep_app, PREP_COMMANDS)):
        functions = cli_app.command_functions(app)
        assert set(functions) == set(commands)
        for name, spec in commands.items():
            doc = " ".join((inspect.getdoc(inspect.unwrap(functions[name])) or "").split())
            assert doc.startswith(spec.summary.rstrip(".")), (name, spec.summary, doc[:80])


def test_a_bad_option_value_is_named_as_typed(cache: Path, tmp_path: Path) -> None:
    """A usage error about one of the command's options names the option (``--scene``), not the
    config field behind it."""
    r = invoke("ftgn-prep", ["render", "--cache", cache, "--split", "val", "--scene", "nope",
                             "--out", tmp_path / "x.png"])  # fmt: skip
    assert r.exit_code == 2 and "--scene: no scene with id 'nope'" in r.output, r.output
    r = invoke("ftgn-prep", ["view", "--cache", cache, "--name", "v", "--split", "nope"])
    assert r.exit_code == 2 and "field '" not in r.output, r.output
    r = invoke("ftgn-prep", ["render", "--cache", cache, "--split", "nope", "--scene", "0",
                             "--out", tmp_path / "x.png"])  # fmt: skip
    assert r.exit_code == 2 and "--split: no split 'nope'" in r.output, r.output


def test_build_cache_says_what_a_wrong_folder_is(cache: Path, tmp_path: Path) -> None:
    """One split's data/ folder, one split's folder, or a cache, given as the raw root: the
    error says which it is and what to pass instead."""
    raw = tmp_path / "raw"
    assert invoke("ftgn-prep", ["synth", raw, "--scenes", "4", "--seed", "2"]).exit_code == 0
    for given, words in ((raw / "val" / "data", "one split's data/ folder"),
                         (raw / "val", "one split's folder"), (cache, "is an ftgn cache")):  # fmt: skip
        r = invoke("ftgn-prep", ["build-cache", given, "--cache", tmp_path / "c"])
        assert r.exit_code == 2 and words in r.output and "release root RAW" in r.output, r.output


def test_train_progress_keeps_the_count_and_eta_at_80_columns() -> None:
    """On an 80-column terminal the bar, "10/20", the elapsed time and the ETA stay; the losses
    shrink to their sum."""
    out = io.StringIO()
    reporter = RichReporter(Console(file=out, force_terminal=True, width=80))
    reporter.on_start(20, 0)
    reporter.on_step(StepInfo(epoch=0, step=10, scenes_per_s=57.0, progress=0.5,
                              losses={"traj": 1.2, "goal": 2.3, "score": 1.7, "total": 5.2}))  # fmt: skip
    reporter.progress.refresh()
    reporter.stop()
    plain = re.sub(r"\x1b\[[0-9;?]*[a-zA-Z]", "", out.getvalue())
    line = [ln for ln in plain.splitlines() if "10/20" in ln][-1]
    assert "━" in line and "ETA" in line and re.search(r"\d:\d\d:\d\d", line), line
    assert "loss 5.200" in line and "57 scenes/s" in line and len(line) <= 80, line


@pytest.mark.slow  # a process per command: the console reads COLUMNS when it starts
def test_every_help_reads_at_80_columns() -> None:
    """At 80 columns each command's help is the plain list: full flag names, no line cut or over
    80, the text beside or under its flag."""
    for tool, app in APPS.items():
        exe = Path(sys.executable).with_name(tool)
        for name, command in get_command(app).commands.items():  # type: ignore[attr-defined]
            res = subprocess.run([str(exe), name, "--help"], capture_output=True, text=True,
                                 env={**os.environ, "COLUMNS": "80"}, check=True)  # fmt: skip
            assert max(len(line) for line in res.stdout.splitlines()) <= 80, (tool, name)
            assert "…" not in res.stdout and "╭" not in res.stdout, (tool, name)
            for param in command.params:
                if param.param_type_name == "option" and not param.hidden:
                    for flag in param.opts:
                        assert flag in res.stdout, (tool, name, flag)
