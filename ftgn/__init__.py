"""ftgn: trajectory forecasting on temporal graphs.

The distribution maps the repository's top-level folders into this namespace:
``pipeline/`` → ``ftgn.pipeline``, ``modeling/`` → ``ftgn.modeling``, ``cli/`` → ``ftgn.cli``,
``schemas/`` → ``ftgn.schemas``.

The public Python API is the names below, importable from ``ftgn`` itself (README, "Use the
shards from your own code"); everything else is internal and may move.

- Caches: :func:`build_cache` (raw files → shards), :func:`open_cache` (one split of a version,
  a path or a URL) → :class:`CacheSplit` (``len``, ``scene(i)``, its typed ``config``),
  :class:`CacheConfig` with :class:`SceneConfig` and :class:`AugmentConfig`, :class:`SceneRecord`.
- Streaming: :class:`ShardStream` (one rank's samples in a seeded, resumable order) and
  :func:`make_loader` → :class:`StreamLoader` (a ``DataLoader`` with ``state_dict`` /
  ``load_state_dict`` that resumes mid-epoch); :func:`collate`: a list of :class:`Sample`
  → one padded :class:`Batch`, whose ``vectors`` columns are named by ``AGENT_COL`` and
  ``LANE_COL`` (feature name → column).
- The model: :class:`ModelConfig` (``TABLE1_ROWS``: the paper's Table 1 presets),
  :func:`build_model` → :class:`FTGN` → :class:`ModelOutput`.
- Metrics: :func:`batch_metrics` and :class:`MetricAccumulator` (argoverse-api's minADE, minFDE,
  MR, brier-minFDE), :func:`evaluate` (a model over a split), :func:`constant_velocity_metrics`
  and :func:`constant_velocity_batch` (the K = 1 baseline).
- Errors: :class:`FtgnError` and its subclasses (``ftgn.errors``).

The names are resolved on first use (PEP 562), so ``import ftgn`` stays cheap and a
pipeline-only user (``open_cache``, ``build_cache``) never imports torch. The map is kept as
strings on purpose: the dataset code version hashes what the shard writer imports, and this
package is one of its parents, so real imports here would make every model edit a new dataset
version.
"""

from __future__ import annotations

import importlib
from typing import Any

from ftgn.errors import (
    CacheError,
    CheckpointError,
    ConfigError,
    CorruptShardError,
    CsvFormatError,
    DataError,
    FtgnError,
    InputError,
    LockedError,
    MapError,
    ScenarioFormatError,
    SequenceError,
    VersionMismatchError,
)

__version__ = "0.1.0"

_LAZY: dict[str, str] = {
    "build_cache": "ftgn.pipeline.cache.builder.driver",
    "open_cache": "ftgn.pipeline.cache.read.split_reader",
    "CacheSplit": "ftgn.pipeline.cache.read.split_reader",
    "CacheConfig": "ftgn.pipeline.config",
    "SceneConfig": "ftgn.pipeline.config",
    "AugmentConfig": "ftgn.pipeline.config",
    "SceneRecord": "ftgn.pipeline.records",
    "AGENT_COL": "ftgn.pipeline.vectors",
    "LANE_COL": "ftgn.pipeline.vectors",
    "ShardStream": "ftgn.modeling.data",
    "StreamLoader": "ftgn.modeling.data",
    "make_loader": "ftgn.modeling.data",
    "collate": "ftgn.modeling.collate",
    "Batch": "ftgn.modeling.batch",
    "Sample": "ftgn.modeling.collate",
    "ModelConfig": "ftgn.modeling.model",
    "TABLE1_ROWS": "ftgn.modeling.model",
    "FTGN": "ftgn.modeling.model",
    "ModelOutput": "ftgn.modeling.model",
    "build_model": "ftgn.modeling.model",
    "batch_metrics": "ftgn.modeling.metrics",
    "MetricAccumulator": "ftgn.modeling.metrics",
    "evaluate": "ftgn.modeling.evaluate",
    "constant_velocity_metrics": "ftgn.modeling.evaluate",
    "constant_velocity_batch": "ftgn.modeling.baselines",
}
"""Public name → the module that defines it (imported on first access)."""

__all__ = [
    *_LAZY,
    "CacheError", "CheckpointError", "ConfigError", "CorruptShardError", "CsvFormatError",
    "DataError", "FtgnError", "InputError", "LockedError", "MapError", "ScenarioFormatError",
    "SequenceError", "VersionMismatchError", "__version__",
]  # fmt: skip


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'ftgn' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value  # later look-ups skip this function
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *__all__})
