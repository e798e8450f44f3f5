"""The bf16 training path (``--precision bf16``): the model runs on bf16 copies of its fp32
weights, made once a step; the fp32 weights stay the only trained state.

Why not autocast (what ``--precision bf16`` did before). ``torch.profiler`` over one dense
batch-64 step (N = 178-199 nodes, 3 size buckets, 144 attention calls) on an AMD EPYC with
AVX512-BF16, 1 thread, self time per op (min of 4 steps): fp32 5.2 s, autocast 4.4 s (and
slower than fp32 with 2 threads: 3.49 s against 2.38-2.87 s in issue #32). Autocast made the
linear products 3.6x faster (``mm`` + ``addmm`` 2.17 -> 0.60 s), but

- torch's CPU attention (``_scaled_dot_product_flash_attention_for_cpu``, 38% of the fp32
  step) gains nothing from bf16: forward 0.61 -> 0.60 s, backward 1.22 -> 2.30 s. It converts
  its blocks to fp32 and runs its softmax loop there, never the 4-5x faster bf16 product;
- LayerNorm runs in fp32 under autocast, so every ``MLPBlock`` goes bf16 -> fp32 -> bf16 and
  every linear casts its input again (``aten::copy_`` calls 1,739 -> 2,454; LayerNorm's
  backward 37 -> 66 ms);
- the weights concatenated per call (the dual-head projections) are new tensors each time,
  which autocast's weight cache cannot reuse: cast again at every call.

What this path does instead:

- :func:`bf16_forward` runs the model (``torch.func.functional_call``) on :func:`compute_copies`
  of its parameters: every layer, LayerNorm and GRU cell included, computes on bf16 tensors
  end to end, with no per-op casts. The casts' backward returns fp32 gradients to the fp32
  parameters, so the optimizer (Adam's state), checkpoints, validation, DDP's all-reduce and
  the parameter hashes see fp32 exactly as before: fp32 master weights. The outputs are widened
  to fp32 for the loss, whose targets stay fp32.
- attention on CPU runs :mod:`.bf16_attention`: bf16 batched products with the mask folded
  in, the softmax in fp32, a hand-written backward, q, k and v from one packed product.

The same step then: 1.9 s (1 thread; products 0.91 s of it, no attention kernel left); the
rest is LayerNorms, copies, softmax and ~100,000 op dispatches (a batch of 64 tiny scenes takes
0.4-0.65 s a step, fp32 or bf16: the floor of this eager model at 4 size buckets).

fp32 and fp64 models never take these paths: their results are unchanged, bit for bit.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import torch
from torch import Tensor, nn
from torch.func import functional_call

from ftgn.modeling.model.output import ModelOutput

if TYPE_CHECKING:
    from ftgn.modeling.batch import Batch


def precision_forward(model: nn.Module, batch: Batch, precision: str) -> ModelOutput:
    """``model(batch)`` as a training step of ``precision`` computes it: bf16 on
    :func:`compute_copies` of the weights (:func:`bf16_forward`), else as is."""
    if precision == "bf16":
        return bf16_forward(model, batch, compute_copies(model))
    out: ModelOutput = model(batch)
    return out


def bf16_forward(model: nn.Module, batch: Batch, params: dict[str, Tensor]) -> ModelOutput:
    """``model(batch)`` computed with ``params`` (:func:`compute_copies`), its outputs widened
    to fp32. The model casts the batch's float32 inputs to its parameters' type (bf16 here).
    ``model`` may be the DDP wrapper of an FTGN (``params`` then carry its ``module.`` prefix):
    DDP still all-reduces the fp32 parameters' gradients."""
    out: ModelOutput = functional_call(model, params, (batch,), strict=False)
    proposals = None if out.proposals is None else out.proposals.float()
    return ModelOutput(out.trajectories.float(), out.logits.float(), out.probabilities.float(),
                       out.goals.float(), proposals)  # fmt: skip


def compute_copies(model: nn.Module, dtype: torch.dtype = torch.bfloat16) -> dict[str, Tensor]:
    """The model's floating parameters cast to ``dtype``: differentiable copies whose backward
    returns fp32 gradients to the fp32 parameters. Made once a step (after the optimizer's
    update), so a weight used many times a step (the memory encoder: 11 times per sub-batch) is
    cast once; its gradient sums in bf16 over those uses, then widens."""
    return {n: p.to(dtype) for n, p in model.named_parameters() if p.is_floating_point()}
