"""Attention for bf16 on CPU: bf16 batched products, fp32 softmax, a hand-written backward.

torch's CPU attention kernel (``_scaled_dot_product_flash_attention_for_cpu``) is no faster in
bf16 than in fp32 and its backward is slower: it converts blocks to fp32 and never uses the bf16
product, which this CPU runs 4-5x faster than fp32's (2720 x 128 x 384, 1 thread: 370-400
against 76-79 GFLOP/s). Here the heads are one batch of bf16 ``bmm``: the scores with the
key mask folded in as an additive bias (``baddbmm``), then p v; the softmax in fp32 (more
exact, and with both conversions 2x faster than torch's bf16 softmax on CPU); a backward of
four products that keeps only q, k, v and the bf16 probabilities. Alone, at
the model's shapes (20 x 2 heads x 136 nodes x 64, forward + backward, 1 thread): 5.4-5.7 ms
against 12-14 ms for torch's kernel in fp32 and 22-24 ms in bf16.

The projections come packed: one linear for q, k and v of a self-attention (one product, and
one for the input's gradient instead of three summed), one for k and v of a cross attention.
Only bf16 models reach this module (:mod:`.layers` routes them here): fp32 and fp64 run
torch's kernel, their results unchanged.
"""

from __future__ import annotations

from typing import Any

import torch
from torch import Tensor

MASKED_SCORE = 10000.0
"""What a masked key's score is lowered by (the official code's additive mask)."""


def attention_bias(mask: Tensor | None, like: Tensor, heads: int, nk: int) -> Tensor:
    """A boolean mask broadcastable to (B, 1, Nq, Nk) (one for every head, as in FTGN) as the
    official code's additive ``-10000 * (1 - M)``: a (heads * B, Nq | 1, Nk) bias in ``like``'s
    dtype. Masked keys get exactly zero weight (their scores sit ~1e4 below the row's
    maximum; every row allows a key). Made from the mask's bytes: bool -> bf16 is ~8x slower."""
    b = like.shape[0]
    if mask is None:
        return like.new_zeros(1, 1, nk)
    if mask.shape[1] != 1:
        raise ValueError("bf16 attention takes one mask for all heads")
    nq = mask.shape[2]
    m = mask.view(torch.uint8).expand(b, heads, nq, nk).transpose(0, 1).reshape(-1, nq, nk)
    return m.to(like.dtype).sub_(1).mul_(MASKED_SCORE)


def _split(t: Tensor, parts: int, heads: int) -> Tensor:
    """(B, N, parts * heads * d) -> (parts, heads * B, N, d), contiguous: the heads of each of
    q, k and v are one batch of dense (N, d) blocks for ``bmm``."""
    b, n, w = t.shape
    d = w // (parts * heads)
    blocks = t.view(b, n, parts, heads, d).permute(2, 3, 0, 1, 4).contiguous()
    return blocks.view(parts, heads * b, n, d)


def _join(t: Tensor, heads: int) -> Tensor:
    """(parts, heads * B, N, d) -> (B, N, parts * heads * d): the inverse of :func:`_split`."""
    parts, hb, n, d = t.shape
    b = hb // heads
    return t.view(parts, heads, b, n, d).permute(2, 3, 0, 1, 4).reshape(b, n, parts * heads * d)


class _Attention(torch.autograd.Function):
    """softmax(q k^T / sqrt(d) + bias) v of every head, heads concatenated.

    ``a``: packed [q | k | v] (B, N, 3 w) when ``kv`` is None, else q (B, Nq, w) with ``kv``
    packed [k | v] (B, Nk, 2 w); w = heads * d; bias: (heads * B | 1, Nq | 1, Nk) ->
    (B, Nq, w). The heads run as one batch of products."""

    @staticmethod
    def forward(ctx: Any, a: Tensor, kv: Tensor | None, bias: Tensor, heads: int) -> Tensor:
        if kv is None:
            q, k, v = _split(a, 3, heads)
        else:
            q, (k, v) = _split(a, 1, heads)[0], _split(kv, 2, heads)
        scale = q.shape[-1] ** -0.5
        wide = torch.promote_types(q.dtype, torch.float32)  # the softmax's type
        s = torch.baddbmm(bias, q, k.transpose(1, 2), alpha=scale)
        p = torch.softmax(s.to(wide), dim=-1).to(q.dtype)
        ctx.save_for_backward(q, k, v, p)
        ctx.scale, ctx.heads, ctx.packed = scale, heads, kv is None
        return _join(torch.bmm(p, v).unsqueeze(0), heads)

    @staticmethod
    def backward(ctx: Any, grad: Tensor) -> tuple[Tensor, Tensor | None, None, None]:
        q, k, v, p = ctx.saved_tensors
        g = _split(grad, 1, ctx.heads)[0]
        grads = q.new_empty(3, *q.shape) if ctx.packed else None
        dq = q.new_empty(1, *q.shape) if grads is None else grads[:1]
        dkv = k.new_empty(2, *k.shape) if grads is None else grads[1:]
        torch.bmm(p.transpose(1, 2), g, out=dkv[1])
        ds = torch._softmax_backward_data(torch.bmm(g, v.transpose(1, 2)), p, -1, p.dtype)
        # beta 0: the products overwrite their outputs, scaled inside the product
        torch.baddbmm(dq[0], ds, k, beta=0.0, alpha=ctx.scale, out=dq[0])
        torch.baddbmm(dkv[0], ds.transpose(1, 2), q, beta=0.0, alpha=ctx.scale, out=dkv[0])
        if grads is not None:
            return _join(grads, ctx.heads), None, None, None
        return _join(dq, ctx.heads), _join(dkv, ctx.heads), None, None


def packed_attention(a: Tensor, kv: Tensor | None, mask: Tensor | None, heads: int) -> Tensor:
    """Attention of packed projections (see :class:`_Attention`); mask: bool broadcastable to
    (B, 1, Nq, Nk). Every query row must allow a key (see :mod:`.layers`)."""
    bias = attention_bias(mask, a, heads, a.shape[1] if kv is None else kv.shape[1])
    out: Tensor = _Attention.apply(a, kv, bias, heads)  # type: ignore[no-untyped-call]  # torch's Function.apply is untyped
    return out
