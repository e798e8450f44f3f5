"""The bf16 training path (``--precision bf16``): its attention kernel's backward, its closeness
to fp32, and that the fp32 weights stay the only trained state. No timing here: the speed is
``make bench``'s bf16 row.

Tolerances are measured: on these scenes (hidden 32 and 128, Table 1 rows 1-7 and the residual
loop, 5 seeds) the bf16 loss lay within 4e-4 (relative) of fp32's and the gradients' cosine
with fp32's was at least 0.989; attention outputs within 0.5%, its gradients within 0.7%.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from scene_factory import make_sample

from ftgn.modeling.batch import Batch
from ftgn.modeling.collate import collate
from ftgn.modeling.model import TABLE1_ROWS, ModelConfig, build_model
from ftgn.modeling.model.bf16 import bf16_forward, compute_copies
from ftgn.modeling.model.bf16_attention import _Attention, attention_bias
from ftgn.modeling.model.layers import CrossAttn, DualAttn, SelfAttn

LOSS_RTOL = 5e-3
"""bf16 loss vs fp32 loss, relative (measured: <= 4e-4)."""
GRAD_COSINE = 0.95
"""Least cosine of the bf16 step's gradient with fp32's (measured: >= 0.989)."""
ATTN_RTOL = 0.02
"""Attention outputs and gradients, relative norm (measured: <= 0.007)."""


def _batch(config: ModelConfig, seed: int) -> Batch:
    rng = np.random.default_rng(seed)
    sizes = [(3, 40), (8, 60), (1, 12), (12, 80)]
    samples = [make_sample(rng, num_agents=a, num_lanes=n, scene_id=f"s{seed}-{i}")
               for i, (a, n) in enumerate(sizes)]  # fmt: skip
    return collate(samples, config=config)


def _masks(b: int, n: int) -> dict[str, torch.Tensor | None]:
    keys = torch.rand(b, 1, 1, n) < 0.6
    steps = torch.rand(b, 1, n, n) < 0.4
    keys[..., 0] = steps[..., 0] = True  # every row allows a key
    return {"keys": keys, "steps": steps, "none": None}


@pytest.mark.parametrize("mask", ["keys", "steps", "none"])
def test_attention_backward_is_exact(mask: str) -> None:
    """The hand-written backward is the gradient of the forward (float64 finite differences)."""
    torch.manual_seed(0)
    m = _masks(2, 7)[mask]
    qkv = torch.randn(2, 7, 3 * 2 * 4, dtype=torch.float64, requires_grad=True)
    q = torch.randn(2, 7, 8, dtype=torch.float64, requires_grad=True)
    kv = torch.randn(2, 7, 16, dtype=torch.float64, requires_grad=True)
    two, one = attention_bias(m, qkv, 2, 7), attention_bias(m, qkv, 1, 7)
    # torch's Function.apply is untyped.
    assert torch.autograd.gradcheck(lambda a: _Attention.apply(a, None, two, 2), (qkv,))  # type: ignore[no-untyped-call]
    assert torch.autograd.gradcheck(lambda a, b: _Attention.apply(a, b, two, 2), (q, kv))  # type: ignore[no-untyped-call]
    assert torch.autograd.gradcheck(lambda a, b: _Attention.apply(a, b, one, 1), (q, kv))  # type: ignore[no-untyped-call]


def _rel(a: torch.Tensor, b: torch.Tensor) -> float:
    return float((a.detach().float() - b).norm() / b.norm())


@pytest.mark.parametrize(
    ("kind", "mask"),
    [("dual", "keys"), ("dual", "steps"), ("self", "keys"), ("self", "steps"), ("cross", "keys")],
)
def test_bf16_attention_is_close_to_fp32(kind: str, mask: str) -> None:
    torch.manual_seed(1)
    b, n, h = 4, 23, 32
    x = torch.randn(b, n, h)
    m = _masks(b, n)[mask]
    assert m is not None
    module = {"dual": DualAttn(h), "self": SelfAttn(h, h // 2, 2), "cross": CrossAttn(h)}[kind]
    args = (x[:, :3], x, m[:, 0, 0]) if kind == "cross" else (x, m)
    ref = module(*args)
    grad = torch.randn_like(ref)
    ref.backward(grad)
    ref_grads = {k: p.grad.clone() for k, p in module.named_parameters() if p.grad is not None}
    module.zero_grad(set_to_none=True)
    low = module.to(torch.bfloat16)
    out = low(*[a.bfloat16() if a.is_floating_point() else a for a in args])
    assert out.dtype == torch.bfloat16
    out.backward(grad.bfloat16())
    assert _rel(out, ref.detach()) < ATTN_RTOL
    for name, p in low.named_parameters():
        if name in ref_grads and not name.endswith("key.bias"):  # softmax-invariant: ~0 in fp32
            assert p.grad is not None and _rel(p.grad, ref_grads[name]) < ATTN_RTOL, name


ROWS = {**{str(r): c for r, c in TABLE1_ROWS.items()},
        "7-residual": dataclasses.replace(TABLE1_ROWS[7], tg_residual=True)}  # fmt: skip


@pytest.mark.parametrize("row", list(ROWS))
def test_bf16_step_is_close_to_fp32(row: str) -> None:
    """Loss and gradients of one step in bf16 next to fp32, from the same weights and batch;
    the gradients arrive in fp32 on the fp32 parameters (the optimizer's master weights)."""
    config = dataclasses.replace(ROWS[row], hidden=32)
    batch = _batch(config, seed=int(row[0]))
    torch.manual_seed(0)
    model = build_model(config).train()
    full = model.loss(batch, model(batch))["total"]
    full.backward()  # type: ignore[no-untyped-call]
    ref = torch.cat([p.grad.flatten() for p in model.parameters() if p.grad is not None])
    model.zero_grad(set_to_none=True)
    output = bf16_forward(model, batch, compute_copies(model))
    assert output.trajectories.dtype == torch.float32
    low = model.loss(batch, output)["total"]
    low.backward()  # type: ignore[no-untyped-call]
    low_f, full_f = float(low.detach()), float(full.detach())
    assert math.isfinite(low_f) and abs(low_f - full_f) <= LOSS_RTOL * abs(full_f)
    grads = [p.grad for p in model.parameters() if p.grad is not None]
    assert all(g.dtype == torch.float32 and torch.isfinite(g).all() for g in grads)
    assert all(p.dtype == torch.float32 for p in model.parameters())
    assert float(F.cosine_similarity(torch.cat([g.flatten() for g in grads]), ref, dim=0)) > (
        GRAD_COSINE
    )


def test_bf16_training_steps_lower_the_loss() -> None:
    """Adam on the fp32 weights, bf16 forward and backward: a few steps on one batch fit it as
    fp32 steps do (the same start, the losses within a loose bound of each other)."""
    config = ModelConfig(hidden=32)
    batch = _batch(config, seed=3)
    losses: dict[str, list[float]] = {}
    for precision in ("fp32", "bf16"):
        torch.manual_seed(0)
        model = build_model(config).train()
        opt = torch.optim.Adam(model.parameters(), lr=1e-3)
        for _ in range(8):
            if precision == "bf16":
                out = bf16_forward(model, batch, compute_copies(model))
            else:
                out = model(batch)
            loss = model.loss(batch, out)["total"]
            opt.zero_grad(set_to_none=True)
            loss.backward()  # type: ignore[no-untyped-call]
            opt.step()
            losses.setdefault(precision, []).append(float(loss.detach()))
    assert losses["bf16"][-1] < losses["bf16"][0]
    assert losses["bf16"][-1] == pytest.approx(losses["fp32"][-1], rel=0.05)


def _ddp_rank(rank: int, world: int, port: int, out: str) -> None:
    """One gloo rank: the DDP-wrapped bf16 step's gradients, and this rank's own."""
    import torch.distributed as dist

    dist.init_process_group("gloo", init_method=f"tcp://127.0.0.1:{port}", rank=rank,
                            world_size=world)  # fmt: skip
    torch.set_num_threads(1)
    config = ModelConfig(hidden=32)
    batch = _batch(config, seed=rank)
    torch.manual_seed(0)
    core = build_model(config)
    ddp = torch.nn.parallel.DistributedDataParallel(core, find_unused_parameters=True)
    # Tensor.backward is untyped in torch's stubs.
    core.loss(batch, bf16_forward(ddp, batch, compute_copies(ddp)))["total"].backward()  # type: ignore[no-untyped-call]
    synced = torch.cat([p.grad.flatten() for p in core.parameters() if p.grad is not None])
    core.zero_grad(set_to_none=True)
    core.loss(batch, bf16_forward(core, batch, compute_copies(core)))["total"].backward()  # type: ignore[no-untyped-call]
    own = torch.cat([p.grad.flatten() for p in core.parameters() if p.grad is not None])
    dist.all_reduce(own)
    torch.save({"synced": synced, "mean": own / world}, f"{out}-{rank}.pt")
    dist.destroy_process_group()


@pytest.mark.slow  # two spawned processes
def test_bf16_step_under_ddp_all_reduces_fp32_gradients(tmp_path: Path) -> None:
    """DDP around the model, the bf16 copies made of the wrapper's parameters: the fp32
    gradients DDP leaves are the mean of the ranks' own bf16-step gradients."""
    import socket

    from torch.multiprocessing.spawn import spawn  # where torch.multiprocessing.spawn is defined

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    out = str(tmp_path / "grads")
    spawn(_ddp_rank, args=(2, port, out), nprocs=2, join=True)  # type: ignore[no-untyped-call]
    for rank in range(2):
        got = torch.load(f"{out}-{rank}.pt")
        assert torch.allclose(got["synced"], got["mean"], rtol=0, atol=1e-7)
