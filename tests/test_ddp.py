"""DDP on CPU: 2 gloo processes launched by torchrun on a tiny synthetic cache.

What is checked: every rank streams a disjoint, equal-size part of the epoch and the parts cover
it; after one epoch the parameters equal those of one process that takes, at each step, the union
of the ranks' batches (the same global batch) from the same seed; rank 0 alone writes checkpoints
and logs; a 2-rank checkpoint resumes in 1 process (at the next epoch boundary).

Not "equal to ``train()`` with world size 1": a single process reads the epoch in another order
(ranks read contiguous blocks of the shard order, for locality; see ``ftgn.modeling.data``), so its
global batches hold other scenes. The equivalence shown is the one DDP promises: the same global
batches give the same updates.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from ftgn.modeling.collate import Sample, collate
from ftgn.modeling.data import ShardStream, make_loader
from ftgn.modeling.model import ModelConfig, build_model
from ftgn.modeling.run.log import tensorboard_available
from ftgn.modeling.train import TrainConfig, load_checkpoint, train
from ftgn.pipeline.cache.builder.driver import build_cache
from ftgn.pipeline.cache.read.split_reader import open_cache
from ftgn.pipeline.config import AugmentConfig, CacheConfig

# The run folder and, per rank, its batches of scene ids.
DdpRun = tuple[Path, list[list[list[str]]]]

pytestmark = pytest.mark.slow  # DDP: torchrun subprocesses: `make test`, not `make test-fast`

WORLD = 2
MODEL = ModelConfig(hidden=32)
TC = TrainConfig(epochs=1, batch_size=8, num_workers=0, log_every=1, threads=1, seed=5)
ATOL = 1e-5
"""Largest allowed |difference| of a parameter after one epoch (4 Adam steps of lr 1e-4, which move
parameters by up to 4e-4; measured: 1.3e-6). gloo's all-reduce and one big batch add the per-scene
gradients in different orders, so gradients agree to float32 rounding (~1e-8)."""
NOISE_GRAD = 1e-6
"""Parameters whose first-step |gradient| is below this are left out of the comparison: their
gradient is (mathematically) zero up to rounding, e.g. the scorer's output bias, to which the
softmax is invariant; Adam divides a gradient by its own magnitude, so rounding noise there becomes
lr-sized steps of either sign (about 13% of the weights of this tiny model)."""

DRIVER = """
import json, os, sys
from pathlib import Path
import torch.distributed as dist
import ftgn.modeling.train as tr

cache, run, tc, model = Path(sys.argv[1]), Path(sys.argv[2]), json.loads(sys.argv[3]), json.loads(sys.argv[4])
batches = []

def recording_collate(samples, config):
    batches.append([s.scene.scene_id for s in samples])
    return collate(samples, config=config)

class LossLog(tr.Reporter):
    logged = []

    def on_step(self, info):
        self.logged.append(info.losses)

collate, tr.collate = tr.collate, recording_collate
result = tr.train(cache_root=cache, split="train", val_split=None, run_dir=run,
                  model_config=tr.from_dict(tr.ModelConfig, model),
                  train_config=tr.from_dict(tr.TrainConfig, tc), reporter=LossLog())
(run / f"batches-{os.environ['RANK']}.json").write_text(json.dumps(batches))
(run / f"losses-{os.environ['RANK']}.json").write_text(json.dumps(LossLog.logged))
dist.destroy_process_group()
"""


def torchrun(args: list[str], cwd: Path) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONWARNINGS": "ignore"}
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone",
           f"--nproc-per-node={WORLD}", *args]  # fmt: skip
    res = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    return res


@pytest.fixture(scope="module")
def cache_root(synth_raw: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("ddp_cache")
    cfg = CacheConfig(scenes_per_shard=8, augment=AugmentConfig(variants=2))
    build_cache(synth_raw, synth_raw / "map_files", root, splits=["train"], config=cfg)
    return root


@pytest.fixture(scope="module")
def ddp_run(cache_root: Path, tmp_path_factory: pytest.TempPathFactory) -> DdpRun:
    """One epoch on 2 ranks; (run folder, per-rank lists of batches of scene ids)."""
    work = tmp_path_factory.mktemp("ddp")
    (work / "driver.py").write_text(DRIVER)
    run = work / "run"
    tc, model = json.dumps(TC.__dict__), json.dumps(MODEL.__dict__)
    torchrun(["driver.py", str(cache_root), str(run), tc, model], cwd=work)
    return run, [json.loads((run / f"batches-{r}.json").read_text()) for r in range(WORLD)]


def rank_batches(cache_root: Path, rank: int) -> list[list[Sample]]:
    """The samples of each of one rank's batches, as ``train()`` streams them."""
    cache = open_cache(cache_root, "train")
    stream = ShardStream(cache, seed=TC.seed, rank=rank, world_size=WORLD, shuffle=True,
                         buffer_size=TC.shuffle_buffer, augment=True)  # fmt: skip
    return list(make_loader(stream, TC.batch_size // WORLD, 0))


def test_ranks_stream_disjoint_equal_parts_that_cover_the_epoch(
    ddp_run: DdpRun, cache_root: Path
) -> None:
    _, batches = ddp_run
    per_rank = [[i for b in rank for i in b] for rank in batches]
    assert [len(b) for b in batches[0]] == [len(b) for b in batches[1]]  # same steps, same sizes
    assert not set(per_rank[0]) & set(per_rank[1])
    everything = [s.scene_id for s in open_cache(cache_root, "train")]
    assert sorted(per_rank[0] + per_rank[1]) == sorted(everything)


def test_parameters_equal_one_process_on_the_same_global_batches(
    ddp_run: DdpRun, cache_root: Path
) -> None:
    run, batches = ddp_run
    parts = [rank_batches(cache_root, r) for r in range(WORLD)]
    for r in range(WORLD):  # the ranks streamed what the stream's plan says
        assert [[s.scene.scene_id for s in b] for b in parts[r]] == batches[r]
    torch.set_num_threads(1)
    torch.manual_seed(TC.seed)
    model = build_model(MODEL)
    start = {k: v.detach().clone() for k, v in model.state_dict().items()}
    optimizer = torch.optim.Adam(model.parameters(), lr=TC.lr_at(0))
    model.train()
    compared: dict[str, torch.Tensor] = {}
    global_losses = []
    for step_parts in zip(*parts, strict=True):
        batch = collate([s for part in step_parts for s in part], config=MODEL)
        loss = model.loss(batch, model(batch))["total"]
        global_losses.append(float(loss.detach()))
        optimizer.zero_grad(set_to_none=True)
        loss.backward()  # type: ignore[no-untyped-call]  # untyped in torch's stubs
        for k, p in model.named_parameters():
            grad = torch.zeros_like(p) if p.grad is None else p.grad.abs()
            compared.setdefault(k, grad > NOISE_GRAD)
        optimizer.step()
    ddp = load_checkpoint(run / "last.pt")
    assert ddp["step"] == len(parts[0]) == 4
    ref = dict(model.named_parameters())
    diffs = [(ddp["model"][k] - p.detach())[compared[k]].abs() for k, p in ref.items()]
    worst = max(float(d.max()) for d in diffs if d.numel())
    moved = max(float((ddp["model"][k] - start[k]).abs().max()) for k in ref)
    share = sum(int(m.sum()) for m in compared.values()) / sum(m.numel() for m in compared.values())
    assert worst <= ATOL < moved and share > 0.8, (worst, moved, share)
    # Rank 0 logs the loss of the global batch (all-reduced), not the loss of its own half.
    logged = [step["total"] for step in json.loads((run / "losses-0.json").read_text())]
    assert logged == pytest.approx(global_losses, rel=1e-4)


def test_rank0_alone_writes_checkpoints_and_logs(ddp_run: DdpRun) -> None:
    run, _ = ddp_run
    names = sorted(p.name for p in run.iterdir() if not p.name.startswith(("batches-", "losses-")))
    events = [n for n in names if n.startswith("events.out.tfevents.")]
    assert len(events) == (1 if tensorboard_available() else 0)  # rank 0's alone
    assert [n for n in names if n not in events] == [
        "config.json",
        "epoch-000.pt",
        "hashes.jsonl",
        "history.json",
        "last.pt",
        "metrics.jsonl",
    ]
    state = load_checkpoint(run / "last.pt")["data_state"]
    assert state["world_size"] == WORLD and state["rank"] == 0


def test_cli_nproc_then_resume_in_one_process(cache_root: Path, tmp_path: Path) -> None:
    """``ftgn train --nproc 2`` (torchrun -m ftgn.cli.ftgn) stops mid-epoch; one process resumes."""
    run = tmp_path / "run"
    cmd = [str(Path(sys.executable).with_name("ftgn")), "train", "--cache", str(cache_root),
           "--out", str(run), "--val-split", "", "--hidden", "32", "--batch-size", "8",
           "--workers", "0", "--threads", "1", "--max-steps", "2", "--nproc", str(WORLD)]  # fmt: skip
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONWARNINGS": "ignore"}
    res = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    assert res.stdout.count("resume with:") == 1  # rank 0 alone reports
    assert f"--nproc {WORLD} --resume {run / 'last.pt'}" in res.stdout  # the real command
    ckpt = load_checkpoint(run / "last.pt")
    assert ckpt["step"] == 2 and ckpt["data_state"]["consumed"] == 8 and ckpt["epoch"] == 0
    resumed = train(cache_root=cache_root, split="train", val_split=None, run_dir=run,
                    model_config=MODEL, resume=run / "last.pt",
                    train_config=TrainConfig(**{**TC.__dict__, "epochs": 2}))  # fmt: skip
    # 2 steps of epoch 0 on 2 ranks, the rest of epoch 0 skipped, epoch 1 whole (32 / 8 steps).
    assert resumed.finished and resumed.epoch == 2 and resumed.step == 2 + 4
