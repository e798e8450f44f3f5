"""Views: new dataset versions that select scenes of existing ones, without copying a shard.

A view is a folder ``ROOT/<name>/`` beside the versions of a cache root, holding two files: its
manifest (layout version 2, ``schemas/derived/view_manifest_v2.json``) and its scene index. Each
shard entry of the manifest names a *source* (an ordinary version of the same root), a shard path
in it and the rows it selects; the reader decodes that shard once and slices the rows out
(``selection.py``). A view of a view points straight at the original versions' shards, so reading
never goes through a chain; its manifest still records its parents, for lineage.

A selection (:class:`ViewSpec`) runs over the parents' scene indexes, in a fixed order:

1. the parents' splits, same names concatenated in parent order (parents: one config, code and
   shard schema: versions built from different raw folders merge);
2. ``splits``: keep only these; 3. ``merge`` … ``merge_as``: these splits become one, in the
   order given (the leaderboard's train + val);
4. ``where``: a polars SQL condition over the index columns (``city = 'PIT' AND
   agent_speed_mps > 5``); 5. ``sample_fraction`` with ``sample_seed``: scene ``s`` stays when
   :func:`sample_value` (a hash of the seed and its id) is below the fraction, so the sample is
   the same for everyone, independent of row order and parents, and a smaller fraction with the
   same seed is a subset of a larger one; 6. ``first``: the first N scenes of each split.

Scene order stays the parents' (split by split), so a view's stream is a pure function of the
view, as a version's is. The view id hashes the parents' ids, the spec, and the index's schema
version and definitions (what ``where`` and "turns" mean); the name is only the folder.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
import time
from collections import Counter
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import polars as pl

from ftgn.errors import CacheError, ConfigError
from ftgn.pipeline.cache import atomic
from ftgn.pipeline.cache import index as ix
from ftgn.pipeline.cache import manifest as mf
from ftgn.pipeline.cache.indexer import index_table
from ftgn.pipeline.cache.selection import is_view, listed_shards, source_versions
from ftgn.pipeline.cache.store import LocalStore, Store, StoreLike, local_path

NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.+-]*")
"""A view or split name: letters, digits and ``_.+-``; a view's may not start with ``v-``."""
COMPATIBLE = ("format", "config", "code_version", "shard_schema_version")
"""What every parent of one view shares."""


@dataclass(frozen=True, kw_only=True)
class ViewSpec:
    """Which scenes a view takes, applied in field order (module docstring)."""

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


def view_id(parent_ids: Sequence[str], spec: ViewSpec) -> str:
    payload = {"parents": list(parent_ids), "spec": spec.to_dict(),
               "index": {"version": ix.INDEX_VERSION, "definitions": ix.DEFINITIONS}}  # fmt: skip
    text = json.dumps(payload, sort_keys=True, separators=(",", ":"))  # canonical JSON
    return hashlib.sha256(text.encode()).hexdigest()


@dataclass(frozen=True, kw_only=True)
class ViewReport:
    name: str
    path: Path
    version_id: str
    splits: dict[str, int]
    """Scenes per split."""
    bytes_written: int
    seconds: float
    up_to_date: bool = False


# --------------------------------------------------------------------------- selection


def _rows_of(parent: Store, manifest: dict[str, Any]) -> pl.DataFrame:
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


# --------------------------------------------------------------------------- making one


def make_view(
    parents: Sequence[StoreLike], name: str, spec: ViewSpec, *, overwrite: bool = False
) -> ViewReport:
    """Make (or confirm) the view ``name`` of ``parents`` (versions or views of one local cache
    root) that ``spec`` selects; no shard is read or written."""
    t0 = time.perf_counter()
    if not NAME.fullmatch(name) or name.startswith("v-") or name == mf.LATEST:
        raise ConfigError(f"view name {name!r}; expected letters, digits and '_.+-', not "
                          "starting with 'v-' (the versions' prefix)", field="name")  # fmt: skip
    stores = [mf.find_version(LocalStore(local_path(p.location if isinstance(p, Store) else p)))
              for p in parents]  # fmt: skip
    if not stores:
        raise ConfigError("a view needs at least one parent (--cache)")
    root = Path(stores[0].location).parent
    if any(Path(s.location).parent != root for s in stores) or len(set(stores)) != len(stores):
        raise ConfigError("a view's parents must be distinct versions or views of one cache root",
                          field="cache")  # fmt: skip
    manifests = [mf.read_manifest(s) for s in stores]
    for s, m in zip(stores[1:], manifests[1:], strict=True):
        differ = [k for k in COMPATIBLE if m.get(k) != manifests[0].get(k)]
        if differ:
            raise ConfigError(f"{s.name} and {stores[0].name} differ in {', '.join(differ)}; "
                              "a view merges versions of one config, code and shard schema "
                              "(see ftgn-prep diff)", field="cache")  # fmt: skip
    vid = view_id([m["version_id"] for m in manifests], spec)
    target = root / name
    done = _existing(target, vid, overwrite)
    if done is not None:
        return ViewReport(name=name, path=target, version_id=vid, splits=done, bytes_written=0,
                          seconds=time.perf_counter() - t0, up_to_date=True)  # fmt: skip
    have = {s for m in manifests for s in m["splits"]}
    rows, split_names = select([_rows_of(s, m) for s, m in zip(stores, manifests, strict=True)],
                               sorted(have), spec)  # fmt: skip
    if rows.height == 0:
        raise ConfigError("the selection is empty: no scene of the parents passes it")
    sources: dict[str, dict[str, Any]] = {}
    for s, m in zip(stores, manifests, strict=True):
        found = {s.name: (s, m)} if not is_view(m) else source_versions(s, m)
        sources.update({k: v[1] for k, v in found.items()})
    used = list(dict.fromkeys(rows["_source"].to_list()))
    splits: dict[str, dict[str, Any]] = {}
    parts = []
    for split in split_names:
        entries, part = shard_entries(rows, split, sources)
        parts.append(part)
        cities = Counter(part["city"].to_list())
        splits[split] = {"scenes": part.height, "cities": dict(sorted(cities.items())),
                         "shards": entries}  # fmt: skip
    table = ix.concat([p.select(list(ix.COLUMNS)) for p in parts])
    blob = ix.index_bytes(table)
    first = manifests[0]
    manifest = {
        "schema": mf.VIEW_SCHEMA["schema"], "schema_version": mf.VIEW_MANIFEST_VERSION,
        "kind": "view", "name": name, "version_id": vid,
        **{k: first[k] for k in COMPATIBLE},
        "parents": [{"name": s.name, "version_id": m["version_id"],
                     "kind": "view" if is_view(m) else "version"}
                    for s, m in zip(stores, manifests, strict=True)],
        "sources": [{"name": k, "version_id": sources[k]["version_id"],
                     "inputs": sources[k].get("inputs", {})} for k in used],
        "spec": spec.to_dict(), "splits": splits, "quarantine": [],
        "index": ix.index_entry(blob, table.height),
    }  # fmt: skip
    mf.validate_manifest(manifest, target / mf.MANIFEST)
    written = _write(target, blob, manifest)
    return ViewReport(name=name, path=target, version_id=vid,
                      splits={s: i["scenes"] for s, i in splits.items()}, bytes_written=written,
                      seconds=time.perf_counter() - t0)  # fmt: skip


def _existing(target: Path, vid: str, overwrite: bool) -> dict[str, int] | None:
    """Scenes per split when ``target`` is already this view; None when it is free or may be
    replaced; a :class:`ConfigError` when something else is there."""
    if not target.exists():
        return None
    try:
        theirs = mf.read_manifest(LocalStore(target))
    except CacheError:
        theirs = None
    if theirs is None or not is_view(theirs):
        raise ConfigError(f"{target} exists and is not a view; choose another --name",
                          path=target)  # fmt: skip
    if theirs["version_id"] == vid:
        try:
            if ix.read_index(LocalStore(target), theirs) is not None:
                return {s: i["scenes"] for s, i in theirs["splits"].items()}
        except CacheError:
            pass
        return None  # this view, damaged: made again
    if not overwrite:
        raise ConfigError(f"view {target.name!r} exists with another selection (id "
                          f"{theirs['version_id'][:16]}); pass --overwrite to replace it",
                          path=target)  # fmt: skip
    return None


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _write(target: Path, blob: bytes, manifest: dict[str, Any]) -> int:
    """Write the view under ``.<name>.incomplete-<pid>``, then rename it into place (replacing
    an older view of that name); the bytes written."""
    tmp = target.with_name(f".{target.name}.incomplete-{os.getpid()}")
    old = target.with_name(f".{target.name}.replaced-{os.getpid()}")
    for stale in target.parent.glob(f".{target.name}.*-*"):  # left by a killed run
        pid = stale.name.rsplit("-", 1)[-1]
        if pid.isdigit() and not _alive(int(pid)):
            shutil.rmtree(stale, ignore_errors=True)
    shutil.rmtree(tmp, ignore_errors=True)
    try:
        tmp.mkdir()
        (tmp / ix.INDEX_FILE).write_bytes(blob)
        atomic.write_json_atomic(tmp / mf.MANIFEST, manifest)
        written = sum(f.stat().st_size for f in tmp.iterdir())
        if target.exists():
            os.rename(target, old)
        os.rename(tmp, target)
    except OSError as exc:
        shutil.rmtree(tmp, ignore_errors=True)
        if old.exists() and not target.exists():
            os.rename(old, target)  # the previous view stays
        raise CacheError(f"cannot write the view ({exc.strerror or exc})", path=target) from exc
    shutil.rmtree(old, ignore_errors=True)
    return written
