"""What a view selects: its spec, and the selection over its parents' scene indexes.

Pure functions over polars tables (plus reading the parents' indexes): ``views/make.py`` turns the
selected rows into a view on disk. The order of the steps is :class:`ViewSpec`'s field order (see
``views/make.py``); the scene order stays the parents'.
"""

from __future__ import annotations

import hashlib
import re
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import Any

import polars as pl

from ftgn.errors import CacheError, ConfigError
from ftgn.pipeline.cache.index import columns as ix
from ftgn.pipeline.cache.index.scene_index import index_table
from ftgn.pipeline.cache.read.shard_sources import is_view, listed_shards
from ftgn.pipeline.cache.store.backends import Store

NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.+-]*")
"""A view or split name: letters, digits and ``_.+-``; a view's may not start with ``v-``."""


@dataclass(frozen=True, kw_only=True)
class ViewSpec:
    """Which scenes a view takes, applied in field order (the steps: ``views/make.py``)."""

    splits: tuple[str, ...] | None = None
    merge: tuple[str, ...] | None = None
    merge_as: str | None = None
    where: str | None = None
    sample_fraction: float | None = None
    sample_seed: int = 0
    first: int | None = None

    def __post_init__(self) -> None:
        if (self.merge is None) != (self.merge_as is None):
            raise ConfigError("--merge and --as go together", field="merge")
        named = [*(self.splits or ()), *(self.merge or ()), *filter(None, [self.merge_as])]
        for name in named:
            if not NAME.fullmatch(name):
                raise ConfigError(f"split name {name!r}; expected letters, digits, '_.+-'")
        if self.merge is not None and len(set(self.merge)) != len(self.merge):
            raise ConfigError(f"--merge names a split twice: {list(self.merge)}", field="merge")
        if self.where is not None and not self.where.strip():
            raise ConfigError("--where is empty", field="where")
        if self.sample_fraction is not None and not 0 < self.sample_fraction <= 1:
            raise ConfigError(f"--sample {self.sample_fraction}; expected a fraction in (0, 1]",
                              field="sample")  # fmt: skip
        if self.sample_seed < 0 or (self.first is not None and self.first < 0):
            raise ConfigError("--seed and --first must be >= 0")

    def to_dict(self) -> dict[str, Any]:
        """The spec as the manifest records it and the id hashes it (the seed only when it
        samples)."""
        out = asdict(self)
        for key in ("splits", "merge"):
            out[key] = None if out[key] is None else list(out[key])
        if self.sample_fraction is None:
            out["sample_seed"] = None
        return out


def sample_value(seed: int, scene_id: str) -> float:
    """Where scene ``scene_id`` falls in [0, 1) for sampling with ``seed``: the first 8 bytes of
    sha256("<seed>:<scene_id>") over 2^64."""
    digest = hashlib.sha256(f"{seed}:{scene_id}".encode()).digest()
    return int.from_bytes(digest[:8], "big") / 2.0**64


def parent_rows(parent: Store, manifest: dict[str, Any]) -> pl.DataFrame:
    """The parent's scene rows with where each comes from: source version, shard path, the row
    in that shard, the shard's own scene count."""
    rows = ix.scenes_of(index_table(parent, manifest))
    entries = {(s, j): e for s, info in manifest["splits"].items()
               for j, e in enumerate(info["shards"])}  # fmt: skip
    keys = list(zip(rows["split"].to_list(), rows["shard"].to_list(), strict=True))
    own = not is_view(manifest)
    source = [parent.name if own else entries[k]["source"] for k in keys]
    path = [entries[k]["path"] for k in keys]
    scenes = [entries[k]["num_scenes" if own else "source_scenes"] for k in keys]
    base = rows["row"].to_list()
    if not own:
        base = [r if entries[k].get("rows") is None else entries[k]["rows"][r]
                for k, r in zip(keys, base, strict=True)]  # fmt: skip
    return rows.with_columns(
        _source=pl.Series(source, dtype=pl.String), _path=pl.Series(path, dtype=pl.String),
        _base=pl.Series(base, dtype=pl.Int64), _scenes=pl.Series(scenes, dtype=pl.Int64),
    )  # fmt: skip


def select(
    tables: Sequence[pl.DataFrame], have: Sequence[str], spec: ViewSpec
) -> tuple[pl.DataFrame, list[str]]:
    """Apply ``spec`` to the parents' rows (in parent order; ``have``: their splits): the
    selected rows in view order, and the view's split names."""
    rows = pl.concat(list(tables), how="vertical").with_row_index("_order")
    have = sorted(have)
    for name in spec.splits or ():
        if name not in have:
            raise ConfigError(f"no split {name!r}; the parents have {have}", field="split")
    if spec.splits is not None:
        rows = rows.filter(pl.col("split").is_in(spec.splits))
    splits = sorted(spec.splits or have)
    for name in spec.merge or ():
        if name not in splits:
            raise ConfigError(f"--merge: no split {name!r} (kept: {splits})", field="merge")
    rank = pl.lit(0)
    if spec.merge is not None and spec.merge_as is not None:
        if spec.merge_as in splits and spec.merge_as not in spec.merge:
            raise ConfigError(f"--as {spec.merge_as!r} is a split already", field="merge_as")
        merged = pl.col("split").is_in(spec.merge)
        rank = pl.when(merged).then(pl.col("split").replace_strict(
            {s: i for i, s in enumerate(spec.merge)}, default=0, return_dtype=pl.Int64)
        ).otherwise(0)  # fmt: skip
        rows = rows.with_columns(_rank=rank, split=pl.when(merged).then(pl.lit(spec.merge_as))
                                 .otherwise(pl.col("split")))  # fmt: skip
        splits = sorted({*(s for s in splits if s not in spec.merge), spec.merge_as})
    else:
        rows = rows.with_columns(_rank=rank)
    rows = rows.sort(["split", "_rank", "_order"])
    if spec.where is not None:
        rows = rows.filter(_condition(rows.select(list(ix.COLUMNS)), spec.where))
    if spec.sample_fraction is not None:
        u = [sample_value(spec.sample_seed, s) for s in rows["scene_id"].to_list()]
        rows = rows.filter(pl.Series(u, dtype=pl.Float64) < spec.sample_fraction)
    if spec.first is not None:
        rows = rows.filter(pl.int_range(pl.len()).over("split") < spec.first)
    dup = rows.group_by(["split", "scene_id"]).len().filter(pl.col("len") > 1)
    if dup.height:
        raise CacheError(
            f"{dup.height} scene ids appear twice in split {dup['split'][0]!r} of this selection "
            f"(first {dup['scene_id'][0]!r}): the parents hold the same scenes"
        )
    return rows, splits


def _condition(table: pl.DataFrame, where: str) -> pl.Series:
    """The boolean column of a polars SQL condition over the index columns."""
    try:
        mask = table.select(pl.sql_expr(where).alias("keep"))["keep"]
    except Exception as exc:  # polars raises SQL, column and compute errors alike
        reason = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        if "valid columns" not in reason:
            reason += f"; the scene index has columns {', '.join(ix.COLUMNS)}"
        raise ConfigError(f"--where {where!r}: {reason}", field="where") from None
    if mask.dtype != pl.Boolean or mask.len() != table.height:
        raise ConfigError(f"--where {where!r} is not a condition (it gives {mask.dtype})",
                          field="where")  # fmt: skip
    return mask.fill_null(False)


def shard_entries(
    rows: pl.DataFrame, split: str, sources: dict[str, dict[str, Any]]
) -> tuple[list[dict[str, Any]], pl.DataFrame]:
    """A split's manifest shard entries (one per run of consecutive rows of one source shard,
    rows ascending) and its index rows renumbered to them."""
    part = rows.filter(pl.col("split") == split)
    src, path, base = part["_source"], part["_path"], part["_base"]
    cut = (src != src.shift(1)) | (path != path.shift(1)) | (base <= base.shift(1))
    part = part.with_columns(shard=cut.fill_null(True).cum_sum().cast(pl.Int32) - 1)
    part = part.with_columns(row=pl.int_range(pl.len(), dtype=pl.Int32).over("shard"))
    entries, first = [], 0
    listed = {name: listed_shards(m) for name, m in sources.items()}
    for _, group in part.group_by(["shard"], maintain_order=True):
        name, shard_path = group["_source"][0], group["_path"][0]
        theirs = listed[name][shard_path][2]
        picked, n = group["_base"].to_list(), int(group["_scenes"][0])
        entries.append({
            "source": name, "path": shard_path, "source_scenes": n,
            "rows": None if picked == list(range(n)) else picked, "first_scene": first,
            "num_scenes": len(picked), "checksum": theirs["checksum"],
            "arrays": theirs["arrays"], "bytes": theirs.get("bytes", 0),
        })  # fmt: skip
        first += len(picked)
    return entries, part
