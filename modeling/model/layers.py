"""Building blocks shared by every FTGN module (FTGN_SPEC §2.0).

Attention masks are boolean, True = may attend, broadcastable to (B, heads, Nq, Nk). Every query
row must allow at least one key (canonical padding gives padded rows the scene's valid nodes), so
no row is ever fully masked and nothing becomes NaN. A boolean mask is the additive
``-10000 * (1 - M)`` of the official code for every row with at least one allowed key.
"""

from __future__ import annotations

from typing import cast

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from ftgn.modeling.model.bf16_attention import packed_attention


class MLPBlock(nn.Module):
    """Linear(in -> out) -> LayerNorm(out) -> ReLU."""

    def __init__(self, in_features: int, out_features: int) -> None:
        super().__init__()
        self.linear = nn.Linear(in_features, out_features)
        self.norm = nn.LayerNorm(out_features)

    def forward(self, x: Tensor) -> Tensor:
        return torch.relu_(self.norm(self.linear(x)))  # in place: LayerNorm keeps its input


class ResCatDecoder(nn.Module):
    """``y = Linear(in + hidden -> out)(concat[x, MLPBlock(in -> hidden)(x)])``."""

    def __init__(self, hidden: int, in_features: int, out_features: int) -> None:
        super().__init__()
        self.mlp = MLPBlock(in_features, hidden)
        self.out = nn.Linear(in_features + hidden, out_features)

    def forward(self, x: Tensor) -> Tensor:
        y: Tensor = self.out(torch.cat([x, self.mlp(x)], dim=-1))
        return y


def attend(q: Tensor, k: Tensor, v: Tensor, mask: Tensor | None) -> Tensor:
    """Scaled dot-product attention, scale 1/sqrt(head_dim).

    q: (B, heads, Nq, d), k / v: (B, heads, Nk, d), mask: bool broadcastable to (B, heads, Nq, Nk).
    Returns (B, Nq, heads * d), heads concatenated in order.
    """
    out = F.scaled_dot_product_attention(q, k, v, attn_mask=mask)
    b, h, n, d = out.shape
    return out.transpose(1, 2).reshape(b, n, h * d)


def _cpu_bf16(x: Tensor) -> bool:
    """bf16 on CPU: attention runs :mod:`.bf16_attention` (torch's CPU kernel gains nothing
    from bf16); every other type and device keeps torch's kernel."""
    return x.dtype == torch.bfloat16 and x.device.type == "cpu"


def _split_heads(x: Tensor, heads: int) -> Tensor:
    """(B, N, heads * d) -> (B, heads, N, d)."""
    b, n, w = x.shape
    return x.view(b, n, heads, w // heads).transpose(1, 2)


class SelfAttn(nn.Module):
    """DenseTNT's GlobalGraph: q = W_q x + b_q, k = W_k x (no bias), v = W_v x + b_v, no output
    projection. ``key_bias`` only decides whether the unused key-bias parameter exists."""

    def __init__(self, hidden: int, head_dim: int, heads: int, *, key_bias: bool = True) -> None:
        super().__init__()
        self.heads, self.head_dim = heads, head_dim
        width = heads * head_dim
        self.query = nn.Linear(hidden, width)
        self.key = nn.Linear(hidden, width, bias=key_bias)
        self.value = nn.Linear(hidden, width)

    def forward(self, x: Tensor, mask: Tensor | None) -> Tensor:
        """x: (B, N, hidden), mask: bool (B, 1 | heads, N | 1, N) -> (B, N, heads * head_dim)."""
        q, k, v = self.query, self.key, self.value
        return self_attention(x, (q.weight, q.bias), k.weight, (v.weight, v.bias), self.heads, mask)


def self_attention(
    x: Tensor,
    query: tuple[Tensor, Tensor],
    key: Tensor,
    value: tuple[Tensor, Tensor],
    heads: int,
    mask: Tensor | None,
) -> Tensor:
    """Per-head attention of q = x W_q^T + b_q, k = x W_k^T, v = x W_v^T + b_v.

    x: (B, N, C) -> (B, N, width)."""
    if _cpu_bf16(x):  # q, k and v from one product (:mod:`.bf16_attention`)
        qkv_bias = torch.cat([query[1], query[1].new_zeros(key.shape[0]), value[1]])
        qkv = F.linear(x, torch.cat([query[0], key, value[0]]), qkv_bias)
        return packed_attention(qkv, None, mask, heads)
    q = _split_heads(F.linear(x, *query), heads)
    k = _split_heads(F.linear(x, key), heads)
    v = _split_heads(F.linear(x, *value), heads)
    return attend(q, k, v, mask)


class DualAttn(nn.Module):
    """Two independent single-head SelfAttn(hidden -> hidden/2), outputs concatenated (no residual,
    no projection): 2 heads of hidden/2, computed as one 2-head attention."""

    def __init__(self, hidden: int, *, key_bias: bool = True) -> None:
        super().__init__()
        self.heads = nn.ModuleList(
            [SelfAttn(hidden, hidden // 2, 1, key_bias=key_bias) for _ in range(2)]
        )

    def forward(self, x: Tensor, mask: Tensor | None) -> Tensor:
        """x: (B, N, hidden), mask: bool (B, 1, N | 1, N) -> (B, N, hidden)."""
        a, b = (cast(SelfAttn, head) for head in self.heads)

        def both(t: Tensor, u: Tensor) -> Tensor:
            return torch.cat([t, u])

        return self_attention(
            x,
            (both(a.query.weight, b.query.weight), both(a.query.bias, b.query.bias)),
            both(a.key.weight, b.key.weight),
            (both(a.value.weight, b.value.weight), both(a.value.bias, b.value.bias)),
            2,
            mask,
        )


class CrossAttn(nn.Module):
    """Single-head cross attention with key bias, scale 1/sqrt(hidden), no projection."""

    def __init__(self, hidden: int) -> None:
        super().__init__()
        self.query = nn.Linear(hidden, hidden)
        self.key = nn.Linear(hidden, hidden)
        self.value = nn.Linear(hidden, hidden)

    def forward(self, query: Tensor, context: Tensor, key_mask: Tensor) -> Tensor:
        """query: (B, Q, H), context: (B, N, H), key_mask: bool (B, N) -> (B, Q, H)."""
        q = self.query(query)
        kv_w = torch.cat([self.key.weight, self.value.weight])
        kv_b = torch.cat([self.key.bias, self.value.bias])
        kv = F.linear(context, kv_w, kv_b)
        if _cpu_bf16(q):
            return packed_attention(q, kv, key_mask[:, None, None, :], 1)
        k, v = kv.unsqueeze(1).chunk(2, dim=-1)
        return attend(q.unsqueeze(1), k, v, key_mask[:, None, None, :])


class TimeEncode(nn.Module):
    """TGN time encoding phi(t) = cos(w t + b); w_j = 10^(-9 j / (dim - 1)), b = 0 at init."""

    def __init__(self, dim: int) -> None:
        super().__init__()
        self.linear = nn.Linear(1, dim)
        with torch.no_grad():
            self.linear.weight.copy_(10.0 ** -torch.linspace(0, 9, dim).view(dim, 1))
            self.linear.bias.zero_()

    def forward(self, t: Tensor) -> Tensor:
        """t: (...) seconds -> (..., dim)."""
        return torch.cos(self.linear(t.unsqueeze(-1)))
