"""The arithmetic floor of a training step: its FLOPs over what this CPU's matrix product does.

``torch.utils.flop_counter`` counts the linear layers but has no formula for the CPU kernel of
scaled-dot-product attention (``_scaled_dot_product_flash_attention_for_cpu``), which is ~40% of a
dense step's work; its formulas for the CUDA kernels (same shapes, same products: QK^T and PV
forward; the scores recomputed and four products backward) are reused for it here.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import torch
from torch.utils.flop_counter import FlopCounterMode, sdpa_backward_flop_count, sdpa_flop_count

_aten = torch.ops.aten


def _sdpa(q: torch.Size, k: torch.Size, v: torch.Size, *_: object, **__: object) -> int:
    return int(sdpa_flop_count(q, k, v))


def _sdpa_backward(
    grad: torch.Size, q: torch.Size, k: torch.Size, v: torch.Size, *_: object, **__: object
) -> int:
    return int(sdpa_backward_flop_count(grad, q, k, v))


def count_flops(fn: Callable[[], object]) -> dict[str, int]:
    """FLOPs of ``fn()`` per operator (``mm``, ``addmm``, ``attention``, ...) and ``total``."""
    mapping = {
        _aten._scaled_dot_product_flash_attention_for_cpu: _sdpa,
        _aten._scaled_dot_product_flash_attention_for_cpu_backward: _sdpa_backward,
    }
    counter = FlopCounterMode(display=False, custom_mapping=mapping)
    with counter:
        fn()
    per_op: dict[str, int] = {}
    for op, n in counter.get_flop_counts().get("Global", {}).items():
        name = str(op).removeprefix("aten.").split(".")[0]
        key = "attention" if "attention" in name else name
        per_op[key] = per_op.get(key, 0) + int(n)
    per_op["total"] = int(counter.get_total_flops())
    return per_op


def matmul_rate(size: int = 2048, repeats: int = 5, rounds: int = 3) -> float:
    """FLOP/s of a (size x size) float32 matrix product on this process's threads, best round."""
    a = torch.randn(size, size)
    torch.mm(a, a)  # warm up: threads, caches
    best = 0.0
    for _ in range(rounds):
        t0 = time.perf_counter()
        for _ in range(repeats):
            torch.mm(a, a)
        best = max(best, repeats * 2 * size**3 / (time.perf_counter() - t0))
    return best
