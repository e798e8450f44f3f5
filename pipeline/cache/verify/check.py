"""Check a whole cache version: manifest, checksums, decodability, offsets and leftovers.

The reader verifies one shard's checksums before decoding it; :func:`verify_cache` goes further
and proves every shard of every split decodes with the schema's dtypes and shapes and that its
offsets are consistent (``consistency.check_columns``), so a cache that verifies clean never fails
mid-epoch. Each problem is one line naming the shard and the array; leftovers of interrupted
builds (``*.incomplete*``) are warnings, not problems. Any store verifies: a local root or a URL.

The scene index is checked too: its sha256 against the manifest, and every derived column of
every row against the decoded shard. A view is checked through its sources: each shard it reads
is verified in its source version (problems named ``<source>/<split>/shard-NNNNN.zarr``), its
selected rows against the shard, and its index against those rows; a missing or replaced source
is a problem, a missing lineage parent that it does not read from a warning.
"""

from __future__ import annotations

import json
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl

from ftgn.errors import CacheError
from ftgn.pipeline.cache.index import columns as ix
from ftgn.pipeline.cache.index.scene_index import dt_s
from ftgn.pipeline.cache.read.shard_sources import is_view, restrict_columns, source_versions
from ftgn.pipeline.cache.store import manifest as mf
from ftgn.pipeline.cache.store.backends import Store, StoreLike, as_store
from ftgn.pipeline.cache.store.checksum import GROUP_KEY, check_shard, combined_checksum
from ftgn.pipeline.cache.store.shard_decode import decode_arrays
from ftgn.pipeline.cache.store.shard_layout import (
    ARRAYS,
    CITY_NAMES,
    SCHEMA_VERSION,
    shard_attrs,
    untext,
)
from ftgn.pipeline.cache.verify import derived_checks as vv
from ftgn.pipeline.cache.verify.consistency import check_columns


@dataclass(kw_only=True)
class VerifyReport:
    version: Store | None
    """The version that was checked (None when none could be found)."""
    problems: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    shards: int = 0
    scenes: int = 0

    @property
    def ok(self) -> bool:
        return not self.problems

    @property
    def version_root(self) -> Path | str | None:
        return None if self.version is None else self.version.location


def verify_cache(where: StoreLike) -> list[str]:
    """Problems of a cache root or version folder, one line each (empty when intact)."""
    return check_cache(where).problems


def check_cache(where: StoreLike) -> VerifyReport:
    """Like :func:`verify_cache`, with warnings and counts for a summary."""
    store = as_store(where)
    if not store.is_dir():
        raise CacheError("no cache here (not a folder)", path=store.where())
    problems = _check_latest(store)
    try:
        version = mf.find_version(store)
    except CacheError as exc:
        return VerifyReport(version=None, problems=[*problems, str(exc)])
    report = VerifyReport(version=version, problems=problems)
    try:
        manifest = mf.read_manifest(version)
    except CacheError as exc:
        report.problems.append(str(exc))
        return report
    if manifest.get("shard_schema_version") != SCHEMA_VERSION:
        report.problems.append(
            f"{version.where(mf.MANIFEST)}: shard schema version "
            f"{manifest.get('shard_schema_version')!r}; this ftgn reads version {SCHEMA_VERSION}"
        )
        return report
    try:
        sources = source_versions(version, manifest) if is_view(manifest) else {}
    except CacheError as exc:
        report.problems.append(str(exc))
        return report
    index = vv.read_index(version, manifest, report.problems, report.warnings)
    for split in sorted(manifest["splits"]):
        _check_split(version, manifest, split, report, sources, index)
    if is_view(manifest):
        vv.check_lineage(version, manifest, sources, report.warnings)
    else:
        _check_quarantine(version, manifest, report)
    if index is not None:
        vv.check_index_layout(version, manifest, index, report.problems)
    _check_leftovers(version, manifest, report)
    return report


def _check_latest(store: Store) -> list[str]:
    """LATEST (of ``store`` as a root, or of a version folder's parent) names a complete
    version."""
    root = store
    if not store.is_file(mf.LATEST) and store.is_file(mf.MANIFEST):
        root = store.parent()
    name = mf.read_latest(root)
    if name is None:
        return []
    if not name or "/" in name or name.startswith(".") or not root.is_file(f"{name}/{mf.MANIFEST}"):
        return [
            f"{root.where(mf.LATEST)}: names {name!r}, which is not a complete version in this root"
        ]
    return []


def _check_split(
    version: Store, manifest: dict[str, Any], split: str, report: VerifyReport,
    sources: dict[str, Any], index: pl.DataFrame | None,
) -> None:  # fmt: skip
    info = manifest["splits"][split]
    total, ids, cities, decoded = 0, Counter[str](), Counter[str](), True
    rows = None if index is None else ix.scenes_of(index, split)
    for position, entry in enumerate(mf.shard_entries(manifest, split)):
        if entry.first_scene != total:
            report.problems.append(
                f"{entry.path}: manifest first_scene {entry.first_scene}; the shards before sum "
                f"to {total}"
            )
        total += entry.num_scenes
        home = vv.shard_home(version, manifest, split, position, sources, report.problems)
        before = len(report.problems)
        found = None if home is None else _check_shard(*home[:5], report, prefix=home[5])
        picked = info["shards"][position].get("rows")
        intact = found is not None and len(report.problems) == before
        if found is not None and picked is not None:  # a view's rows of a consistent shard
            found = restrict_columns(found, np.asarray(picked)) if intact else None
        decoded = decoded and found is not None
        if found is not None:
            ids.update(untext(found["scene_id"], errors="replace"))
            codes = found["city"].tolist() if found["city"].ndim == 1 else []
            cities.update(CITY_NAMES.get(int(c), "?") for c in codes)
        if found is not None and intact and rows is not None:
            label = f"{version.where(ix.INDEX_FILE)}: split {split!r} shard {position}"
            want = ix.scene_rows(found, split=split, shard=position, dt_s=dt_s(manifest))
            got = rows.filter(pl.col("shard") == position)
            report.problems.extend(ix.row_problems(label, got, want))
        report.shards += 1
    report.scenes += total
    if info.get("scenes") != total:
        report.problems.append(
            f"manifest: split {split!r} says {info.get('scenes')} scenes; its shards hold {total}"
        )
    dup = sorted(k for k, n in ids.items() if n > 1)
    if dup:
        report.problems.append(
            f"split {split!r}: {len(dup)} scene ids appear in several shards (first {dup[0]!r})"
        )
    if decoded and dict(sorted(cities.items())) != info.get("cities", {}):
        report.problems.append(
            f"manifest: split {split!r} cities {info.get('cities')}; shards hold {dict(cities)}"
        )


def _check_shard(
    version: Store, manifest: dict[str, Any], split: str, index: int, entry: mf.ShardEntry,
    report: VerifyReport, *, prefix: str = "",
) -> dict[str, np.ndarray] | None:  # fmt: skip
    """Append the shard's problems (named with ``prefix``, a view's source); its decoded columns
    when they decode."""
    start = len(report.problems)
    try:
        return _check_one_shard(version, manifest, split, index, entry, report)
    finally:
        report.problems[start:] = [prefix + p for p in report.problems[start:]]


def _check_one_shard(
    version: Store, manifest: dict[str, Any], split: str, index: int, entry: mf.ShardEntry,
    report: VerifyReport,
) -> dict[str, np.ndarray] | None:  # fmt: skip
    label = entry.path
    report.problems.extend(check_shard(version, entry.path, entry.arrays))
    if not version.is_dir(entry.path):
        return None
    missing = sorted((set(ARRAYS) | {GROUP_KEY}) - set(entry.arrays))
    if missing:
        report.problems.append(f"{label}: manifest records no checksum for arrays {missing}")
    if combined_checksum(entry.arrays) != entry.checksum:
        report.problems.append(f"{label}: manifest checksum does not match its array checksums")
    decoded = decode_arrays(version, entry.path)
    report.problems.extend(f"{label}: {p}" for p in decoded.problems)
    if decoded.problems:
        return None
    cols, attrs, cfg = decoded.columns, decoded.attrs, manifest["config"]
    dims = {
        "obs_steps": cfg["scene"]["obs_steps"],
        "future_steps": 0 if split.startswith("test") else cfg["scene"]["future_steps"],
        "augment_variants": cfg["augment"]["variants"],
    }
    want_attrs = shard_attrs(
        version_id=manifest["version_id"], split=split, index=index, obs_steps=dims["obs_steps"],
        future_steps=dims["future_steps"], augment_variants=dims["augment_variants"],
    )  # fmt: skip
    for key, want in want_attrs.items():
        if attrs.get(key) != want:
            report.problems.append(
                f"{label}: attribute {key!r} is {attrs.get(key)!r}; expected {want!r}"
            )
    problems = check_columns(
        label, cols, dims=dims, num_scenes=entry.num_scenes,
        max_lane_points=cfg["scene"]["max_lane_points"],
    )  # fmt: skip
    report.problems.extend(problems)
    return cols


def _check_quarantine(version: Store, manifest: dict[str, Any], report: VerifyReport) -> None:
    where = version.where(mf.QUARANTINE)
    try:
        text = version.read_bytes(mf.QUARANTINE).decode("utf-8")
        rows = [json.loads(line) for line in text.splitlines() if line]
    except FileNotFoundError:
        report.problems.append(
            f"{where}: missing (the manifest lists {len(manifest['quarantine'])})"
        )
        return
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        report.problems.append(f"{where}: unreadable ({exc})")
        return
    if rows != manifest["quarantine"]:
        report.problems.append(
            f"{where}: {len(rows)} entries differ from the manifest's {len(manifest['quarantine'])}"
        )


def _check_leftovers(version: Store, manifest: dict[str, Any], report: VerifyReport) -> None:
    """Shard folders that the manifest does not list; leftovers of interrupted builds."""
    listed = {s["path"] for info in manifest["splits"].values() for s in info.get("shards", [])}
    for folder in (e for e in version.entries() if e.is_dir):
        for entry in version.entries(folder.name):
            rel = f"{folder.name}/{entry.name}"
            if ".incomplete" in entry.name:
                report.warnings.append(f"{rel}: leftover of an interrupted build (safe to delete)")
            elif entry.name.endswith(".zarr") and rel not in listed:
                report.problems.append(f"{rel}: shard folder not listed in the manifest")
