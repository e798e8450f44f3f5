"""FTGN's training augmentation, cached as parameters (FTGN_SPEC §3.3).

Variant k of a scene is a scale s ~ U[scale_min, scale_max) for the whole scene and one offset
delta ~ N(0, std² I) per polyline with at least ``min_vectors_for_offset`` vectors. The parameters
derive only from what defines them: the augment config (:func:`augment_key`), the scene id and k.
So every machine loads the same variant, and so does a cache rebuilt by newer code: an earlier
derivation keyed them by the dataset version id, which hashes the code version, so any change to
the pipeline's code re-drew every augmentation, gave another training set and moved trained
models' metrics (issue #19).

Decision: the cache stores the parameters (one float per scene and two per node and variant) and
the loader applies them, instead of materializing augmented geometry: a variant then costs ~8 bytes
per polyline instead of a full copy of the scene. The temporal edges are *not* recomputed: like the
official code they describe the unaugmented geometry, which is what "agent k drives near lane l"
means; scaling by s is a similarity, so recomputed edges would equal the originals with the
threshold scaled by s, and per-polyline noise of 0.2 m would only flip borderline pairs.
"""

from __future__ import annotations

import dataclasses
import hashlib
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from ftgn.pipeline.config import AugmentConfig, config_hash
from ftgn.pipeline.records import F32
from ftgn.pipeline.vectors import AGENT_COL, LANE_COL, VectorSet


@dataclass(frozen=True, eq=False)
class AugmentParams:
    scale: float
    offsets: F32
    """(N, 2) float32 per-node offset (m); zero where the polyline is too short."""


@lru_cache(maxsize=16)  # hashed once per config, not once per scene
def augment_key(config: AugmentConfig) -> str:
    """The hash of the config's canonical JSON without ``variants``: the number of variants only
    says how many are drawn, so a cache with 8 variants holds the 4 of one with 4 as its first."""
    return config_hash(dataclasses.replace(config, variants=0))


def variant_rng(key: str, scene_id: str, variant: int) -> np.random.Generator:
    """Counter-style RNG keyed by (augment key, scene id, variant): order-independent."""
    digest = hashlib.sha256(f"augment/{key}/{scene_id}/{variant}".encode()).digest()
    return np.random.Generator(np.random.Philox(key=int.from_bytes(digest[:16], "little")))


def derive_params(
    scene_id: str, vectors_per_node: np.ndarray, config: AugmentConfig
) -> tuple[F32, F32]:
    """All variants of one scene: ``scales (K,)`` and ``offsets (N, K, 2)``, float32. They do not
    depend on the dataset version, the code version or the shard a scene lands in."""
    k_total = config.variants
    key = augment_key(config)
    n = vectors_per_node.shape[0]
    scales = np.zeros(k_total, np.float32)
    offsets = np.zeros((n, k_total, 2), np.float32)
    eligible = vectors_per_node >= config.min_vectors_for_offset
    for k in range(k_total):
        rng = variant_rng(key, scene_id, k)
        scales[k] = rng.uniform(config.scale_min, config.scale_max)
        delta = rng.normal(0.0, config.offset_std_m, size=(n, 2))
        offsets[:, k] = np.where(eligible[:, None], delta, 0.0)
    return scales, offsets


_AGENT_XY = np.array([AGENT_COL[c] for c in ("start_x", "start_y", "end_x", "end_y")])
_LANE_XY = np.array([LANE_COL[c] for c in ("start_x", "start_y", "end_x", "end_y")])


def apply_augmentation(
    vectors: VectorSet, future_xy: F32, params: AugmentParams, min_vectors: int = 3
) -> tuple[VectorSet, F32]:
    """Scale and shift the vectors' start/end points as the official code does.

    Polylines with fewer than ``min_vectors`` vectors stay untouched while the labels are scaled,
    and the lanes' pre-pre columns are left alone: both quirks of the reference implementation,
    kept so that augmented training matches it.
    """
    values = vectors.values.copy()
    counts = np.diff(vectors.polyline_offsets)
    node_of_vec = np.repeat(np.arange(counts.shape[0]), counts)
    eligible = (counts >= min_vectors)[node_of_vec]
    is_agent = node_of_vec < vectors.num_agents
    delta = params.offsets[node_of_vec]
    s = np.float32(params.scale)
    for cols, rows in ((_AGENT_XY, eligible & is_agent), (_LANE_XY, eligible & ~is_agent)):
        block = values[np.ix_(rows, cols)] * s
        block[:, [0, 2]] += delta[rows, 0:1]
        block[:, [1, 3]] += delta[rows, 1:2]
        values[np.ix_(rows, cols)] = block
    out = VectorSet(
        values=values, polyline_offsets=vectors.polyline_offsets, num_agents=vectors.num_agents
    )
    return out, (future_xy * s).astype(np.float32)
