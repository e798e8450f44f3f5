"""Fingerprints of a training run: its parameters and the order it saw its data in (issue #19).

A run records, after every optimizer step, one digest per parameter tensor, their combined hash
and a running hash of the scene ids of every batch so far (``RUN/hashes.jsonl``, and the last
ones in each checkpoint). Two runs of the same cache version, config, seed and thread count are
bitwise equal when these agree step by step; ``ftgn repro`` re-runs a run and compares them.
"""

from __future__ import annotations

import hashlib
from collections.abc import Iterable, Mapping

import torch

DIGEST_BYTES = 8
"""Per-tensor digest length (blake2b): 16 hex digits, enough to tell two tensors apart."""


def tensor_digest(t: torch.Tensor) -> str:
    """Digest of a tensor's dtype, shape and bytes (its exact values)."""
    h = hashlib.blake2b(digest_size=DIGEST_BYTES)
    t = t.detach().cpu().contiguous()
    h.update(f"{t.dtype}{tuple(t.shape)}".encode())
    h.update(t.reshape(-1).view(torch.uint8).numpy().tobytes() if t.numel() else b"")
    return h.hexdigest()


def state_digests(state: Mapping[str, torch.Tensor]) -> dict[str, str]:
    """One digest per tensor of a state dict, in its order."""
    return {name: tensor_digest(t) for name, t in state.items()}


def combined_hash(digests: Mapping[str, str]) -> str:
    """sha256 of the (name, digest) pairs in order: the parameters' hash."""
    h = hashlib.sha256()
    for name, d in digests.items():
        h.update(f"{name}={d};".encode())
    return h.hexdigest()


def params_hash(state: Mapping[str, torch.Tensor]) -> str:
    return combined_hash(state_digests(state))


ORDER_START = hashlib.sha256(b"ftgn-data-order").hexdigest()
"""The data-order hash of a run before its first step."""


def next_order_hash(previous: str, scene_ids: Iterable[str]) -> str:
    """The running data-order hash after one more batch: sha256(previous, the batch's ids)."""
    h = hashlib.sha256(previous.encode())
    h.update(("\n".join(scene_ids) + "\n\n").encode())
    return h.hexdigest()
