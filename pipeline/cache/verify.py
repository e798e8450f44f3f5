"""Check a whole cache version: manifest, checksums, decodability, offsets and leftovers.

The reader verifies one shard's checksums before decoding it; :func:`verify_cache` goes further
and proves every shard of every split decodes with the schema's dtypes and shapes and that its
offsets are consistent (counts sum to the flat lengths, edge indices address existing nodes), so
a cache that verifies clean never fails mid-epoch. Each problem is one line naming the shard and
the array; leftovers of interrupted builds (``*.incomplete*``) are warnings, not problems.
"""

from __future__ import annotations

import json
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import zarr

from ftgn.errors import CacheError
from ftgn.pipeline.cache import manifest as mf
from ftgn.pipeline.cache.reader import ShardInfo, check_shard
from ftgn.pipeline.cache.shard import (
    ARRAYS,
    CITY_NAMES,
    SCHEMA_VERSION,
    SHARD_SCHEMA,
    combined_checksum,
)

COUNT_OF_LEVEL = {
    "agent": "scene_num_agents",
    "agent_point": "agent_num_points",
    "lane": "scene_num_lanes",
    "lane_point": "lane_num_points",
    "edge": "frame_num_edges",
}
"""Level → the parent-level array whose sum is the level's row count."""


@dataclass(kw_only=True)
class VerifyReport:
    version_root: Path | None
    problems: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    shards: int = 0
    scenes: int = 0

    @property
    def ok(self) -> bool:
        return not self.problems


def verify_cache(path: str | Path) -> list[str]:
    """Problems of a cache root or version folder, one line each (empty when intact)."""
    return check_cache(path).problems


def check_cache(path: str | Path) -> VerifyReport:
    """Like :func:`verify_cache`, with warnings and counts for a summary."""
    p = Path(path)
    if not p.is_dir():
        raise CacheError("no cache here (not a folder)", path=p)
    problems = _check_latest(p)
    try:
        root = mf.resolve_version(p)
    except CacheError as exc:
        return VerifyReport(version_root=None, problems=[*problems, str(exc)])
    report = VerifyReport(version_root=root, problems=problems)
    try:
        manifest = mf.read_manifest(root)
    except CacheError as exc:
        report.problems.append(str(exc))
        return report
    if manifest.get("shard_schema_version") != SCHEMA_VERSION:
        report.problems.append(
            f"{root / mf.MANIFEST}: shard schema version "
            f"{manifest.get('shard_schema_version')!r}; this ftgn reads version {SCHEMA_VERSION}"
        )
        return report
    for split, info in sorted(manifest["splits"].items()):
        _check_split(root, manifest, split, info, report)
    _check_quarantine(root, manifest, report)
    _check_leftovers(root, manifest, report)
    return report


def _check_latest(p: Path) -> list[str]:
    """LATEST (of ``p`` as a root, or of a version folder's parent) names a complete version."""
    latest = p / mf.LATEST
    if not latest.is_file() and (p / mf.MANIFEST).is_file():
        latest = p.parent / mf.LATEST
    if not latest.is_file():
        return []
    name = latest.read_text(encoding="utf-8", errors="replace").strip()
    target = latest.parent / name
    if not name or "/" in name or name.startswith(".") or not (target / mf.MANIFEST).is_file():
        return [f"{latest}: names {name!r}, which is not a complete version in this root"]
    return []


def _shard_infos(split: str, info: dict[str, Any], report: VerifyReport) -> list[ShardInfo]:
    out = []
    for k, s in enumerate(info.get("shards", [])):
        try:
            out.append(
                ShardInfo(s["path"], int(s["first_scene"]), int(s["num_scenes"]), s["checksum"],
                          dict(s["arrays"]))
            )  # fmt: skip
        except (KeyError, TypeError, ValueError) as exc:
            report.problems.append(f"manifest: split {split!r} shard entry {k} malformed ({exc})")
    return out


def _check_split(
    root: Path, manifest: dict[str, Any], split: str, info: dict[str, Any], report: VerifyReport
) -> None:
    shards = _shard_infos(split, info, report)
    total, ids, cities, decoded = 0, Counter[str](), Counter[str](), True
    for s in shards:
        if s.first_scene != total:
            report.problems.append(
                f"{s.path}: manifest first_scene {s.first_scene}; the shards before sum to {total}"
            )
        total += s.num_scenes
        found = _check_shard(root, manifest, split, s, report)
        decoded = decoded and found is not None
        if found is not None:
            ids.update(found[0])
            cities.update(found[1])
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
    root: Path, manifest: dict[str, Any], split: str, info: ShardInfo, report: VerifyReport
) -> tuple[list[str], list[str]] | None:
    """Append the shard's problems; its (scene ids, cities) when it decodes."""
    label = info.path
    checksum_problems = check_shard(root, info)
    report.problems.extend(checksum_problems)
    if not (root / info.path).is_dir():
        return None
    missing = sorted((set(ARRAYS) | {"zarr.json"}) - set(info.arrays))
    if missing:
        report.problems.append(f"{label}: manifest records no checksum for arrays {missing}")
    if combined_checksum(info.arrays) != info.checksum:
        report.problems.append(f"{label}: manifest checksum does not match its array checksums")
    cols, attrs, problems = _decode(root / info.path, label)
    report.problems.extend(problems)
    if cols is None:
        return None
    cfg = manifest["config"]
    want_attrs = {
        "schema_version": SCHEMA_VERSION, "version_id": manifest["version_id"], "split": split,
        "obs_steps": cfg["scene"]["obs_steps"], "augment_variants": cfg["augment"]["variants"],
    }  # fmt: skip
    for key, want in want_attrs.items():
        if attrs.get(key) != want:
            report.problems.append(
                f"{label}: attribute {key!r} is {attrs.get(key)!r}; expected {want!r}"
            )
    dims = {
        "obs_steps": cfg["scene"]["obs_steps"],
        "future_steps": 0 if split.startswith("test") else cfg["scene"]["future_steps"],
        "augment_variants": cfg["augment"]["variants"],
    }
    problems = check_columns(
        label, cols, dims=dims, num_scenes=info.num_scenes,
        max_lane_points=cfg["scene"]["max_lane_points"],
    )  # fmt: skip
    report.problems.extend(problems)
    ids = _text(cols["scene_id"])
    codes = cols["city"].tolist() if cols["city"].ndim == 1 else []
    return ids, [CITY_NAMES.get(int(c), "?") for c in codes]


def _decode(
    path: Path, label: str
) -> tuple[dict[str, np.ndarray] | None, dict[str, Any], list[str]]:
    """Decode every schema array separately, so that a failure names its array."""
    try:
        group = zarr.open_group(str(path), mode="r", zarr_format=3)
        attrs = dict(group.attrs)
    except Exception as exc:  # zarr raises many types for damaged stores
        return None, {}, [f"{label}: group metadata unreadable ({type(exc).__name__}: {exc})"]
    cols: dict[str, np.ndarray] = {}
    problems = []
    for name, spec in ARRAYS.items():
        try:
            arr = group[name]
            data = np.asarray(arr[...])
        except Exception as exc:
            problems.append(
                f"{label}: array {name!r} cannot be decoded ({type(exc).__name__}: {exc})"
            )
            continue
        if str(data.dtype) != spec["dtype"]:
            problems.append(
                f"{label}: array {name!r} has dtype {data.dtype}; expected {spec['dtype']}"
            )
            continue
        chunk = path / name / "c" / "/".join(["0"] * max(data.ndim, 1))
        if data.size and not chunk.is_file():
            problems.append(f"{label}: array {name!r} chunk file missing (would read as zeros)")
            continue
        cols[name] = data
    return (None if problems else cols), attrs, problems


def _text(blob: np.ndarray) -> list[str]:
    return blob.tobytes().decode("utf-8", errors="replace").split("\n") if blob.size else []


def _bad(
    label: str, name: str, mask: np.ndarray, what: str, values: np.ndarray | None = None
) -> list[str]:
    """One line for all rows of ``name`` where ``mask`` holds: how many, and the first."""
    bad = np.flatnonzero(mask)
    if bad.size == 0:
        return []
    i = int(bad[0])
    value = "" if values is None else f": {values[i]}"
    return [f"{label}: array {name!r} has {bad.size} {what} (first at row {i}{value})"]


def check_columns(
    label: str, cols: dict[str, np.ndarray], *, dims: dict[str, int], num_scenes: int,
    max_lane_points: int,
) -> list[str]:  # fmt: skip
    """Shape, offset and value problems of one decoded shard (pure; ``label`` names the shard)."""
    ids = _text(cols["scene_id"])
    tracks = _text(cols["agent_track_id"])
    out = []
    if len(ids) != num_scenes:
        out.append(
            f"{label}: array 'scene_id' lists {len(ids)} scenes; the manifest says {num_scenes}"
        )
    if len(set(ids)) != len(ids) or "" in ids:
        out.append(f"{label}: array 'scene_id' has empty or repeated ids")
    counts = {"scene": len(ids), "bytes": -1}
    for level, name in COUNT_OF_LEVEL.items():
        counts[level] = int(cols[name].astype(np.int64).sum())
    counts["node"] = counts["agent"] + counts["lane"]
    for name, spec in ARRAYS.items():
        if spec["level"] == "bytes":
            continue
        inner = tuple(d if isinstance(d, int) else dims[d] for d in spec.get("inner", []))
        want = (counts[spec["level"]], *inner)
        if cols[name].shape != want:
            out.append(
                f"{label}: array {name!r} has shape {cols[name].shape}; the {spec['level']} "
                f"counts give {want}"
            )
    if out:
        return out  # offsets are inconsistent; value checks would index out of range
    if len(tracks) != counts["agent"]:
        out.append(
            f"{label}: array 'agent_track_id' lists {len(tracks)} ids for {counts['agent']} agents"
        )
    return out + _check_values(label, cols, dims["obs_steps"], max_lane_points)


def _check_values(label: str, c: dict[str, np.ndarray], obs: int, max_lane: int) -> list[str]:
    out: list[str] = []
    n_agents = c["scene_num_agents"].astype(np.int64)
    n_lanes = c["scene_num_lanes"].astype(np.int64)
    a_start = np.concatenate([[0], np.cumsum(n_agents)])
    out += _bad(
        label, "city", ~np.isin(c["city"], list(CITY_NAMES)), "unknown city codes", c["city"]
    )
    out += _bad(label, "scene_num_agents", n_agents < 1, "scenes without an AGENT", n_agents)
    kind = c["agent_kind"]
    out += _bad(label, "agent_kind", ~np.isin(kind, [0, 1, 2]), "unknown kind codes", kind)
    for name in ("agent_object_type", "agent_category"):
        codes = list(SHARD_SCHEMA["enums"][ARRAYS[name]["enum"]].values())
        out += _bad(label, name, ~np.isin(c[name], codes), "unknown codes", c[name])
    first = np.zeros(kind.shape[0], bool)
    first[a_start[:-1][n_agents > 0]] = True
    out += _bad(
        label, "agent_kind", first & (kind != 0), "scenes whose node 0 is not the AGENT", kind
    )
    npts = c["agent_num_points"].astype(np.int64)
    out += _bad(
        label,
        "agent_num_points",
        (npts < 2) | (npts > obs),
        f"agents outside 2..{obs} points",
        npts,
    )
    frame = c["agent_frame"].astype(np.int64)
    out += _bad(label, "agent_frame", frame >= obs, f"frames >= obs_steps {obs}", frame)
    p_first = np.zeros(frame.shape[0], bool)
    p_first[np.cumsum(npts)[:-1]] = True
    if frame.size:
        step = np.diff(frame, prepend=-1)
        out += _bad(
            label,
            "agent_frame",
            (step <= 0) & ~p_first,
            "frames not increasing within an agent",
            frame,
        )
    lpts = c["lane_num_points"].astype(np.int64)
    out += _bad(
        label,
        "lane_num_points",
        (lpts < 2) | (lpts > max_lane),
        f"lanes outside 2..{max_lane} points",
        lpts,
    )
    for name, allowed in (("lane_turn", [-1, 0, 1]), ("lane_intersection", [-1, 1]),
                          ("lane_traffic_control", [-1, 1])):  # fmt: skip
        out += _bad(label, name, ~np.isin(c[name], allowed), f"values outside {allowed}", c[name])
    lane_scene = np.repeat(np.arange(n_lanes.shape[0]), n_lanes)
    lid = c["lane_id"]
    if lid.size > 1:
        same = lane_scene[1:] == lane_scene[:-1]
        out += _bad(label, "lane_id", np.concatenate([[False], same & (lid[1:] <= lid[:-1])]),
                    "lane ids not ascending within a scene", lid)  # fmt: skip
    out += _check_edges(label, c, n_agents, n_lanes)
    for name in ("origin_city_xy", "rotation_rad", "obs_time_s", "future_xy", "agent_xy", "lane_xy",
                 "aug_scale", "aug_offset"):  # fmt: skip
        flat = c[name].reshape(c[name].shape[0], -1)
        out += _bad(label, name, ~np.isfinite(flat).all(axis=1), "rows with NaN or inf")
    return out


def _check_edges(
    label: str, c: dict[str, np.ndarray], n_agents: np.ndarray, n_lanes: np.ndarray
) -> list[str]:
    fe = c["frame_num_edges"].astype(np.int64)
    s, t_obs = fe.shape
    scene = np.repeat(np.arange(s), fe.sum(axis=1))
    frame = np.repeat(np.tile(np.arange(t_obs), s), fe.reshape(-1))
    src, dst = c["edge_src"].astype(np.int64), c["edge_dst"].astype(np.int64)
    nodes = (n_agents + n_lanes)[scene]
    out = _bad(
        label,
        "edge_src",
        (src < 0) | (src >= n_agents[scene]),
        "sources that are not agents of their scene",
        src,
    )
    out += _bad(
        label, "edge_dst", (dst < src) | (dst >= nodes), "targets outside src..num_nodes-1", dst
    )
    if src.size > 1 and not out:
        key = ((scene * t_obs + frame) * 32768 + src) * 32768 + dst
        out += _bad(label, "edge_src", np.concatenate([[False], np.diff(key) <= 0]),
                    "edges not sorted and unique within a frame", src)  # fmt: skip
    return out


def _check_quarantine(root: Path, manifest: dict[str, Any], report: VerifyReport) -> None:
    path = root / mf.QUARANTINE
    if not path.is_file():
        report.problems.append(
            f"{path}: missing (the manifest lists {len(manifest['quarantine'])})"
        )
        return
    try:
        rows = [json.loads(line) for line in path.read_text(encoding="utf-8").splitlines() if line]
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        report.problems.append(f"{path}: unreadable ({exc})")
        return
    if rows != manifest["quarantine"]:
        report.problems.append(
            f"{path}: {len(rows)} entries differ from the manifest's {len(manifest['quarantine'])}"
        )


def _check_leftovers(root: Path, manifest: dict[str, Any], report: VerifyReport) -> None:
    """Shard folders on disk that the manifest does not list."""
    listed = {s["path"] for info in manifest["splits"].values() for s in info.get("shards", [])}
    for d in sorted(x for x in root.iterdir() if x.is_dir()):
        for entry in sorted(d.iterdir()):
            rel = f"{d.name}/{entry.name}"
            if ".incomplete" in entry.name:
                report.warnings.append(f"{rel}: leftover of an interrupted build (safe to delete)")
            elif entry.name.endswith(".zarr") and rel not in listed:
                report.problems.append(f"{rel}: shard folder not listed in the manifest")
