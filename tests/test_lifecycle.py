"""A run's lifecycle from the command line: a real SIGINT saves `last.pt` after the step it came
in and says how to go on; a run folder without a checkpoint offers --overwrite; resume keeps the
run's settings; outputs are never replaced without --overwrite."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from ftgn.errors import ConfigError
from ftgn.modeling.checkpoints import load_checkpoint
from ftgn.modeling.distributed import DistInfo
from ftgn.modeling.run.folder import claim_run_dir
from ftgn.pipeline.cache.builder.driver import build_cache
from ftgn.pipeline.config import CacheConfig

FTGN = str(Path(sys.executable).parent / "ftgn")


@pytest.fixture(scope="module")
def cache(synth_raw: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("interrupt_cache")
    build_cache(synth_raw, synth_raw / "map_files", root, config=CacheConfig(scenes_per_shard=8))
    return root


def steps_logged(run: Path) -> int:
    path = run / "metrics.jsonl"
    if not path.is_file():
        return 0
    return sum(1 for line in path.read_text().splitlines() if '"train"' in line)


@pytest.mark.slow  # a real training process, stopped by a real SIGINT
@pytest.mark.parametrize("workers", [0, 1])
def test_sigint_saves_the_step_it_stopped_at(cache: Path, tmp_path: Path, workers: int) -> None:
    run = tmp_path / "int"
    cmd = [FTGN, "train", "--cache", str(cache), "--out", str(run), "--hidden", "16",
           "--batch-size", "4", "--max-steps", "100000", "--checkpoint-every", "5",
           "--workers", str(workers), "--val-split", "", "--threads", "1"]  # fmt: skip
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            # its own process group, SIGINT not ignored: a terminal's Ctrl-C
                            # reaches the loader workers too, also where the tests run in the
                            # background (which starts children with SIGINT ignored)
                            start_new_session=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))  # fmt: skip
    deadline = time.monotonic() + 120
    while steps_logged(run) < 7 and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.05)
    assert proc.poll() is None, proc.communicate()
    os.killpg(proc.pid, signal.SIGINT)  # the whole group, as a terminal's Ctrl-C
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, out + err
    ckpt = load_checkpoint(run / "last.pt")
    step = int(ckpt["step"])
    assert step >= 7 and steps_logged(run) == step  # saved the last step done, not step 5
    assert f"interrupted at step {step}" in err and f"--resume {run / 'last.pt'}" in err
    assert not list(run.glob("*.tmp*")), "a half-written checkpoint was left"
    # Resume goes on from there.
    more = [*cmd[:cmd.index("--max-steps") + 1], str(step + 2),
            *cmd[cmd.index("--max-steps") + 2:], "--resume", str(run / "last.pt")]  # fmt: skip
    res = subprocess.run(more, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stdout + res.stderr
    assert load_checkpoint(run / "last.pt")["step"] == step + 2


def test_a_run_folder_without_a_checkpoint_offers_overwrite(tmp_path: Path) -> None:
    """Killed before its first checkpoint: the folder holds logs only; the message must not
    send the user to a last.pt that is not there."""
    run = tmp_path / "run"
    run.mkdir()
    (run / "config.json").write_text(json.dumps({}))
    (run / "metrics.jsonl").write_text("")
    info = DistInfo(rank=0, world_size=1, local_rank=0)
    with pytest.raises(ConfigError) as exc:
        claim_run_dir(run, info, resuming=False, overwrite=False)
    assert "no checkpoint" in str(exc.value) and "--overwrite" in str(exc.value)
    assert "--resume" not in str(exc.value)
    claim_run_dir(run, info, resuming=False, overwrite=True)
    assert not (run / "metrics.jsonl").exists()


def test_ctrl_c_handler_is_restored() -> None:
    """Training puts its SIGINT handler back when it ends (a library call must not change the
    process for good)."""
    from ftgn.modeling.run.stop_request import StopRequest

    outer = signal.getsignal(signal.SIGINT)  # SIG_IGN where pytest runs as a background job
    before = signal.default_int_handler  # an interactive process's
    signal.signal(signal.SIGINT, before)
    try:
        with StopRequest() as stop:
            assert signal.getsignal(signal.SIGINT) != before
            os.kill(os.getpid(), signal.SIGINT)  # the first: a request, no exception
            time.sleep(0.01)
            assert stop.requested
            with pytest.raises(KeyboardInterrupt):  # the second: at once
                os.kill(os.getpid(), signal.SIGINT)
                time.sleep(0.5)
        assert signal.getsignal(signal.SIGINT) == before
        # A process started with SIGINT ignored (nohup, a background job) keeps ignoring it.
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        with StopRequest():
            assert signal.getsignal(signal.SIGINT) == signal.SIG_IGN
    finally:
        signal.signal(signal.SIGINT, outer)


def test_resume_keeps_the_runs_settings_and_refuses_a_contradiction(
    cache: Path, tmp_path: Path
) -> None:
    """A resumed run is the run it was: settings not given again stay the checkpoint's (threads
    included), ones that may change do when given, a model or recipe option that contradicts
    the checkpoint is refused (exit 2) naming both values."""
    from typer.testing import CliRunner

    from ftgn.cli.ftgn import app

    run = tmp_path / "t2"
    base = ["train", "--cache", str(cache), "--out", str(run), "--workers", "0",
            "--val-split", ""]  # fmt: skip
    first = CliRunner().invoke(app, [*base, "--hidden", "16", "--batch-size", "4", "--threads",
                                     "1", "--max-steps", "2"])  # fmt: skip
    assert first.exit_code == 0, first.output
    resume = ["--resume", str(run / "last.pt")]
    again = CliRunner().invoke(app, [*base, *resume, "--max-steps", "3"])
    assert again.exit_code == 0, again.output
    saved = load_checkpoint(run / "last.pt")
    assert saved["step"] == 3 and saved["train_config"]["threads"] == 1
    assert saved["model_config"]["hidden"] == 16 and saved["train_config"]["batch_size"] == 4
    assert json.loads((run / "config.json").read_text())["train"]["threads"] == 1
    for extra, words in ((["--hidden", "32"], "hidden 32 (checkpoint: 16)"),
                         (["--row", "1"], "tg False (checkpoint: True)"),
                         (["--lr", "0.5"], "lr 0.5 (checkpoint: 0.0001)"),
                         (["--batch-size", "8"], "batch_size 8 (checkpoint: 4)")):  # fmt: skip
        res = CliRunner().invoke(app, [*base, *resume, "--max-steps", "4", *extra])
        assert res.exit_code == 2 and words in res.output, (extra, res.output)
        assert load_checkpoint(run / "last.pt")["step"] == 3  # untouched
    same = CliRunner().invoke(app, [*base, *resume, "--max-steps", "4", "--hidden", "16",
                                    "--threads", "2"])  # fmt: skip
    assert same.exit_code == 0, same.output
    assert load_checkpoint(run / "last.pt")["train_config"]["threads"] == 2


@pytest.mark.slow  # trains one step, predicts and reports twice
def test_outputs_are_not_replaced_without_overwrite(cache: Path, tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from ftgn.cli.ftgn import app

    run = tmp_path / "run"
    r = CliRunner().invoke(app, ["train", "--cache", str(cache), "--out", str(run), "--hidden",
                                 "16", "--batch-size", "4", "--max-steps", "1", "--workers", "0",
                                 "--val-split", ""])  # fmt: skip
    assert r.exit_code == 0, r.output
    ck = ["--checkpoint", str(run / "last.pt"), "--cache", str(cache)]
    preds = tmp_path / "preds.h5"
    for args, target in ((["predict", *ck, "--out", str(preds), "--max-scenes", "2"], preds),
                         (["eval", *ck, "--split", "val", "--max-scenes", "2", "--report",
                           str(tmp_path / "report"), "--worst", "1"],
                          tmp_path / "report" / "report.json")):  # fmt: skip
        first = CliRunner().invoke(app, args)
        assert first.exit_code == 0, first.output
        before = target.stat().st_mtime_ns
        again = CliRunner().invoke(app, args)
        assert again.exit_code == 2 and "--overwrite" in again.output, again.output
        assert target.stat().st_mtime_ns == before  # untouched
        replaced = CliRunner().invoke(app, [*args, "--overwrite"])
        assert replaced.exit_code == 0, replaced.output


@pytest.mark.slow  # builds two versions into one root, trains and replays two steps
def test_repro_opens_the_runs_own_version(synth_raw: Path, tmp_path: Path) -> None:
    """Another version built into the same root moves LATEST; repro still replays the run on
    the version it trained on."""
    from ftgn.modeling.model import ModelConfig
    from ftgn.modeling.repro import repro
    from ftgn.modeling.train import TrainConfig, train

    root = tmp_path / "cache"
    build_cache(synth_raw, synth_raw / "map_files", root, config=CacheConfig(scenes_per_shard=8))
    first = (root / "LATEST").read_text().strip()
    run = tmp_path / "run"
    train(cache_root=root, split="train", val_split=None, run_dir=run,
          model_config=ModelConfig(hidden=16),
          train_config=TrainConfig(batch_size=4, max_steps=2, num_workers=0, threads=1))  # fmt: skip
    build_cache(synth_raw, synth_raw / "map_files", root, config=CacheConfig(scenes_per_shard=4))
    assert (root / "LATEST").read_text().strip() != first
    result = repro(run, steps=2)
    assert result.divergence is None, result.divergence


def test_a_finished_build_leaves_no_lock_and_a_resume_no_false_eta(
    synth_raw: Path, tmp_path: Path
) -> None:
    """No ``.lock`` in a finished version; a rebuild that reuses every shard prints no ETA
    made from the reused shards' near-zero time."""
    from typer.testing import CliRunner

    from ftgn.cli.prep import app as prep

    root = tmp_path / "cache"
    build_cache(synth_raw, synth_raw / "map_files", root, config=CacheConfig(scenes_per_shard=8))
    version = root / (root / "LATEST").read_text().strip()
    assert not (version / ".lock").exists()
    args = ["build-cache", str(synth_raw), "--maps", str(synth_raw / "map_files"), "--cache",
            str(root), "--scenes-per-shard", "8", "--workers", "0"]  # fmt: skip
    res = CliRunner().invoke(prep, args)
    assert res.exit_code == 0, res.output
    lines = [ln for ln in res.output.splitlines() if ln.startswith("scenes ")]
    assert lines and all("ETA ?" in ln or "(100%)" in ln for ln in lines), lines
    assert not (version / ".lock").exists()


@pytest.mark.slow  # trains 3 + 3 steps, then replays them
def test_repro_replays_each_segment_as_it_ran(cache: Path, tmp_path: Path) -> None:
    """A run resumed with other threads is replayed in the same two parts, each with its own
    threads, and matches bit for bit."""
    from ftgn.modeling.model import ModelConfig
    from ftgn.modeling.repro import replay_plan, repro
    from ftgn.modeling.train import TrainConfig, train

    run = tmp_path / "run"
    tc = TrainConfig(batch_size=4, max_steps=3, num_workers=0, threads=1)
    train(cache_root=cache, split="train", val_split=None, run_dir=run,
          model_config=ModelConfig(hidden=16), train_config=tc)  # fmt: skip
    train(cache_root=cache, split="train", val_split=None, run_dir=run,
          model_config=ModelConfig(hidden=16), resume=run / "last.pt",
          train_config=TrainConfig(**{**tc.__dict__, "max_steps": 6, "threads": 2}))  # fmt: skip
    config = json.loads((run / "config.json").read_text())
    assert [(g["from_step"], g["threads"]) for g in config["segments"]] == [(0, 1), (3, 2)]
    assert replay_plan(config, 6, threads=None, num_workers=None, default=(None, 0)) == [
        (3, 1, 0), (6, 2, 0)]  # fmt: skip
    assert replay_plan(config, 2, threads=None, num_workers=None, default=(None, 0)) == [
        (2, 1, 0)]  # fmt: skip
    result = repro(run)
    assert result.steps == 6 and result.divergence is None, result.divergence


def test_version_mismatch_names_the_matching_folder(synth_raw: Path, tmp_path: Path) -> None:
    """A checkpoint used with a root whose newest version is another: the error names the
    folder of the version it was trained on."""
    from typer.testing import CliRunner

    from ftgn.cli.ftgn import app
    from ftgn.modeling.model import ModelConfig
    from ftgn.modeling.train import TrainConfig, train

    root = tmp_path / "cache"
    build_cache(synth_raw, synth_raw / "map_files", root, config=CacheConfig(scenes_per_shard=8))
    first = root / (root / "LATEST").read_text().strip()
    run = tmp_path / "run"
    train(cache_root=root, split="train", val_split=None, run_dir=run,
          model_config=ModelConfig(hidden=16),
          train_config=TrainConfig(batch_size=4, max_steps=1, num_workers=0, threads=1))  # fmt: skip
    build_cache(synth_raw, synth_raw / "map_files", root, config=CacheConfig(scenes_per_shard=4))
    res = CliRunner().invoke(app, ["eval", "--checkpoint", str(run / "last.pt"), "--cache",
                                   str(root), "--max-scenes", "2"])  # fmt: skip
    assert res.exit_code != 0 and f"pass --cache {first}" in res.output, res.output
    ok = CliRunner().invoke(app, ["eval", "--checkpoint", str(run / "last.pt"), "--cache",
                                  str(first), "--max-scenes", "2"])  # fmt: skip
    assert ok.exit_code == 0, ok.output


@pytest.mark.slow  # synthesizes 400 scenes, builds, is stopped by a real SIGINT, resumes
def test_sigint_stops_a_build_that_a_rerun_resumes(tmp_path: Path) -> None:
    """Ctrl-C (to the process group) during build-cache: one line, exit 130, no shard a reader
    would accept half-written; the rerun reuses the finished shards and verify passes."""
    prep = str(Path(sys.executable).parent / "ftgn-prep")
    raw, cache = tmp_path / "raw", tmp_path / "cache"
    subprocess.run([prep, "synth", str(raw), "--scenes", "400", "--seed", "3"], check=True,
                   capture_output=True)  # fmt: skip
    cmd = [prep, "build-cache", str(raw), "--maps", str(raw / "map_files"), "--cache", str(cache),
           "--workers", "0", "--scenes-per-shard", "2"]  # fmt: skip
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))  # fmt: skip
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None:
        shards = list(cache.glob("v-*/train/shard-*"))
        if len([s for s in shards if not s.name.startswith(".")]) >= 3:
            break
        time.sleep(0.02)
    assert proc.poll() is None, "the build ended before it could be interrupted"
    os.killpg(proc.pid, signal.SIGINT)
    out, err = proc.communicate(timeout=300)
    assert proc.returncode == 130, out + err
    assert err.strip().startswith("error: interrupted") and "Traceback" not in err, err
    assert not list(cache.glob("v-*/manifest.json")), "an interrupted build wrote a manifest"
    again = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert again.returncode == 0, again.stdout + again.stderr
    verify = subprocess.run([prep, "verify", "--cache", str(cache)], capture_output=True, text=True)
    assert verify.returncode == 0 and verify.stdout.startswith("ok "), verify.stdout + verify.stderr
