"""Size buckets: run a padded batch as a few sub-batches of similar node counts.

Under canonical padding every scene's outputs are independent of the rest of its batch, so
splitting a batch changes nothing but the work: attention costs ~ B * N^2 and the row-wise layers
~ B * N, with N the largest scene of the (sub-)batch. One large scene no longer pads all others.
"""

from __future__ import annotations

import itertools

import numpy as np
import torch
from torch import Tensor

BUCKET_OVERHEAD_SCENES = 2.0
"""Fixed cost of one extra sub-batch, in scenes of the largest size (Python and kernel overhead)."""


def size_buckets(num_nodes: Tensor, max_buckets: int, hidden: int) -> list[Tensor]:
    """Scenes (int64 index tensors) grouped by node count into <= ``max_buckets`` sub-batches.

    Scenes are sorted by node count and cut into contiguous groups minimizing
    ``sum_g B_g * N_g * (N_g + 1.5 hidden) + overhead``: attention plus projections per scene.
    num_nodes: (B,) int64.
    """
    b = int(num_nodes.shape[0])
    order = torch.argsort(num_nodes, stable=True)
    if max_buckets <= 1 or b < 2:
        return [order]
    n = num_nodes[order].cpu().numpy().astype(np.float64)
    row = n * (n + 1.5 * hidden)  # per-scene cost when n is the group's largest
    overhead = BUCKET_OVERHEAD_SCENES * row[-1]
    i, j = np.arange(b + 1)[:, None], np.arange(b + 1)[None, :]
    cost = np.where(j > i, (j - i) * row[np.maximum(j - 1, 0)] + overhead, np.inf)  # [i, j)
    best = np.full(b + 1, np.inf)
    best[0] = 0.0
    cuts: list[np.ndarray] = []
    total = [np.inf]
    for _ in range(min(max_buckets, b)):
        options = best[:, None] + cost
        cuts.append(options.argmin(axis=0))
        best = options.min(axis=0)
        total.append(best[b])
    groups = int(np.argmin(total))
    bounds = [b]
    for g in range(groups, 0, -1):
        bounds.append(int(cuts[g - 1][bounds[-1]]))
    bounds.reverse()
    return [order[lo:hi] for lo, hi in itertools.pairwise(bounds)]


def inverse_order(groups: list[Tensor]) -> Tensor:
    """Index that maps the concatenated group outputs back to batch order."""
    order = torch.cat(groups)
    inv = torch.empty_like(order)
    inv[order] = torch.arange(order.shape[0], device=order.device)
    return inv
