"""The shard format: scene records → one Zarr v3 group (arrays and attributes), and back.

Layout and dtypes come from ``schemas/shard_v2.json``. Ragged levels are flat arrays whose
per-item counts live in the parent level; every array is a single chunk so a reader decodes a
whole shard with one call per array and slices in numpy. :func:`decode_arrays` is the one
decoder of ``verify``, ``stats`` and the indexer (``stats`` asks for the few arrays it needs;
``verify`` gets every failing array named); the reader decodes the file bytes that it has just
checksummed. Both go through :func:`decode_files` (blosc on the chunks, the same values without
zarr's ~5 ms of Python per array) for a shard laid out as :func:`write_shard` writes it, and
through zarr for any other layout or damage, which names what is wrong. :func:`write_shard`
writes the files zarr 3 writes for the same arrays, without zarr (its import and per-array
Python were ~0.5 s of a 3.8 s build of 1,000 dense scenes); zarr is imported only where a
group is opened.
"""

from __future__ import annotations

import json
import threading
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numcodecs import Blosc, blosc

from ftgn.errors import CorruptShardError
from ftgn.pipeline.cache.store import StoreLike, as_store
from ftgn.pipeline.records import SceneRecord
from ftgn.schemas import load_schema

SHARD_SCHEMA = load_schema("shard_v2")
SCHEMA_VERSION: int = SHARD_SCHEMA["version"]
ARRAYS: dict[str, dict[str, Any]] = SHARD_SCHEMA["arrays"]
CITY_CODES: dict[str, int] = SHARD_SCHEMA["enums"]["city"]
CITY_NAMES: dict[int, str] = {v: k for k, v in CITY_CODES.items()}
SHARD_INFO = "shard.json"
"""Sidecar written last inside a shard: its scene ids, checksums and counts."""
SHARD_KIND = "ftgn-shard"
"""The ``schema`` attribute of every shard group."""


def shard_bytes(where: StoreLike, rel: str = "") -> int:
    """A shard's size: every byte of its folder on disk (array chunks, Zarr metadata and the
    :data:`SHARD_INFO` sidecar). The one definition behind the manifest's per-shard ``bytes``
    and every bytes-per-scene figure (``ftgn.pipeline.cache.stats.bytes_per_scene``)."""
    return sum(as_store(where).files(rel).values())


def _offsets(counts: np.ndarray) -> np.ndarray:
    out = np.zeros(counts.shape[0] + 1, np.int64)
    np.cumsum(counts, out=out[1:])
    return out


def _text(items: Sequence[str]) -> np.ndarray:
    return np.frombuffer("\n".join(items).encode("utf-8"), np.uint8)


def untext(blob: np.ndarray, *, errors: str = "strict") -> list[str]:
    """The strings of a text array (UTF-8, newline-joined); ``errors`` as for ``bytes.decode``."""
    return blob.tobytes().decode("utf-8", errors=errors).split("\n") if blob.size else []


def scene_columns(
    scenes: Sequence[SceneRecord],
    aug_scale: np.ndarray,
    aug_offset: np.ndarray,
    *,
    obs_steps: int,
    future_steps: int,
) -> dict[str, np.ndarray]:
    """Concatenate records into the flat arrays of the shard schema (pure).

    A shard whose files were all quarantined has no scenes; its arrays are then empty but keep
    their inner shapes.
    """

    def stack(values: list[np.ndarray], inner: tuple[int, ...]) -> np.ndarray:
        return np.stack(values) if values else np.zeros((0, *inner))

    def cat(name: str, dtype: str) -> np.ndarray:
        parts = [np.asarray(getattr(s, name)) for s in scenes]
        return np.concatenate(parts).astype(dtype, copy=False) if parts else np.zeros(0, dtype)

    cols: dict[str, np.ndarray] = {
        "scene_id": _text([s.scene_id for s in scenes]),
        "city": np.array([CITY_CODES[s.city] for s in scenes], np.int8),
        "origin_city_xy": stack([s.origin_city_xy for s in scenes], (2,)).astype(np.float64),
        "rotation_rad": np.array([s.rotation_rad for s in scenes], np.float64),
        "start_timestamp_s": np.array([s.start_timestamp_s for s in scenes], np.float64),
        "obs_time_s": stack([s.obs_time_s for s in scenes], (obs_steps,)).astype(np.float32),
        "future_xy": stack([s.future_xy for s in scenes], (future_steps, 2)).astype(np.float32),
        "scene_num_agents": np.array([s.num_agents for s in scenes], np.uint16),
        "scene_num_lanes": np.array([s.num_lanes for s in scenes], np.uint16),
        "frame_num_edges": stack([np.diff(s.edge_offsets) for s in scenes], (obs_steps,)).astype(
            np.uint16
        ),
        "agent_kind": cat("agent_kind", "int8"),
        "agent_object_type": cat("agent_object_type", "int8"),
        "agent_category": cat("agent_category", "int8"),
        "agent_num_points": np.concatenate(
            [np.zeros(0, np.int64)] + [np.diff(s.agent_offsets) for s in scenes]
        ).astype(np.uint8),
        "agent_track_id": _text([t for s in scenes for t in s.agent_track_id]),
        "agent_xy": cat("agent_xy", "float32").reshape(-1, 2),
        "agent_frame": cat("agent_frame", "uint8"),
        "lane_id": cat("lane_id", "int64"),
        "lane_num_points": np.concatenate(
            [np.zeros(0, np.int64)] + [np.diff(s.lane_offsets) for s in scenes]
        ).astype(np.uint8),
        "lane_turn": cat("lane_turn", "int8"),
        "lane_intersection": cat("lane_intersection", "int8"),
        "lane_traffic_control": cat("lane_traffic_control", "int8"),
        **lane_label_columns(scenes),
        "lane_xy": cat("lane_xy", "float32").reshape(-1, 2),
        "edge_src": cat("edge_src", "int16"),
        "edge_dst": cat("edge_dst", "int16"),
        "aug_scale": aug_scale.astype(np.float32),
        "aug_offset": aug_offset.astype(np.float32),
    }
    return cols


def lane_label_columns(scenes: Sequence[SceneRecord]) -> dict[str, np.ndarray]:
    """``lane_type``, ``lane_left_mark``, ``lane_right_mark`` over the scenes' lanes."""
    labels = [s.lane_labels() for s in scenes]
    return {
        name: np.concatenate([np.zeros(0, np.int8)] + [lab[k] for lab in labels]).astype(np.int8)
        for k, name in enumerate(("lane_type", "lane_left_mark", "lane_right_mark"))
    }


def shard_attrs(
    *, version_id: str, split: str, index: int, obs_steps: int, future_steps: int,
    augment_variants: int,
) -> dict[str, Any]:  # fmt: skip
    """The attributes of a shard group: what a reader checks before it trusts the arrays."""
    return {
        "schema": SHARD_KIND, "schema_version": SCHEMA_VERSION, "version_id": version_id,
        "split": split, "index": index, "obs_steps": obs_steps, "future_steps": future_steps,
        "augment_variants": augment_variants,
    }  # fmt: skip


def _array_metadata(data: np.ndarray, level: int) -> dict[str, Any]:
    """The ``zarr.json`` zarr 3 writes for ``data`` as one chunk of C-order little-endian bytes
    compressed by blosc (zstd at ``level``, byte shuffle: it groups the exponent bytes of floats
    and the high bytes of ints together); a test holds it to zarr's own, byte for byte."""
    return {
        "shape": list(data.shape),
        "data_type": data.dtype.name,
        "chunk_grid": {"name": "regular", "configuration": {
            "chunk_shape": [max(1, n) for n in data.shape]}},
        "chunk_key_encoding": {"name": "default", "configuration": {"separator": "/"}},
        "fill_value": 0.0 if data.dtype.kind == "f" else 0,
        "codecs": [
            # zarr names no byte order for 1-byte types
            {"name": "bytes", **({"configuration": {"endian": "little"}}
                                 if data.dtype.itemsize > 1 else {})},
            {"name": "blosc", "configuration": {
                "typesize": data.dtype.itemsize, "cname": "zstd", "clevel": level,
                "shuffle": "shuffle", "blocksize": 0}},
        ],
        "attributes": {},
        "zarr_format": 3,
        "node_type": "array",
        "storage_transformers": [],
    }  # fmt: skip


def _chunk_key(name: str, ndim: int) -> str:
    """The file of array ``name``'s one chunk, relative to the shard (zarr 3's default key
    encoding: ``c/0`` for a 1-D array, ``c/0/0`` for a 2-D one, ...)."""
    return f"{name}/c/" + "/".join(["0"] * max(ndim, 1))


def _metadata_bytes(meta: Mapping[str, Any]) -> bytes:
    return json.dumps(meta, indent=2, allow_nan=True).encode()  # zarr 3's encoding of zarr.json


def write_shard(
    path: Path, columns: dict[str, np.ndarray], attrs: dict[str, Any], level: int
) -> None:
    """Write every column as a one-chunk array of a new Zarr v3 group at ``path`` (a fresh
    folder). The files are those zarr 3 writes for the same arrays, byte for byte (a test
    writes both), made here without zarr: its import (0.26-0.4 s) and ~6 ms of Python per
    array were ~0.5 s of a 3.8 s 1,000-scene dense build. Readers open them with zarr or
    :func:`decode_files`."""
    path.mkdir(parents=True, exist_ok=False)
    group = {"attributes": attrs, "zarr_format": 3, "node_type": "group"}
    (path / "zarr.json").write_bytes(_metadata_bytes(group))
    for name in ARRAYS:
        data = np.ascontiguousarray(
            columns[name], dtype=np.dtype(ARRAYS[name]["dtype"]).newbyteorder("<")
        )
        folder = path / name
        folder.mkdir()
        (folder / "zarr.json").write_bytes(_metadata_bytes(_array_metadata(data, level)))
        if data.size:  # zarr writes no chunk for an empty array
            chunk = path / _chunk_key(name, data.ndim)
            chunk.parent.mkdir(parents=True)
            chunk.write_bytes(_compress(data, level))


_BLOSC_SETTING = threading.Lock()


@contextmanager
def _blosc_in_this_thread() -> Iterator[None]:
    """Blosc without threads of its own, as zarr calls it: blosc's threads place a compressed
    chunk's blocks in the order they finish (other bytes on each run), and a loader worker, a
    process for a core, has no core to give them. zarr's import turns them off for the whole
    process; here the switch is the caller's and put back after (under a lock: it is a global)."""
    with _BLOSC_SETTING:
        threads = blosc.use_threads
        blosc.use_threads = False
        try:
            yield
        finally:
            blosc.use_threads = threads


def _compress(data: np.ndarray, level: int) -> bytes:
    """``data``'s bytes as one blosc chunk (zstd at ``level``, byte shuffle), as zarr makes it."""
    codec = Blosc(cname="zstd", clevel=level, shuffle=Blosc.SHUFFLE, blocksize=0,
                  typesize=data.dtype.itemsize)  # fmt: skip
    with _blosc_in_this_thread():
        return bytes(codec.encode(data.reshape(-1).view(np.uint8)))


def _view(a: np.ndarray) -> np.ndarray:
    return a


@dataclass(frozen=True, eq=False)
class ShardData:
    """A decoded shard: its flat arrays and the offsets that slice them into scenes."""

    columns: dict[str, np.ndarray]
    attrs: dict[str, Any]
    scene_ids: list[str]
    track_ids: list[str]
    agent_start: np.ndarray
    lane_start: np.ndarray
    apoint_offsets: np.ndarray
    lpoint_offsets: np.ndarray
    edge_offsets: np.ndarray
    node_start: np.ndarray
    frame_edges: np.ndarray
    """(scenes, frames + 1) int32 offsets of each frame's edges within its scene."""

    def __len__(self) -> int:
        return len(self.scene_ids)

    def scene(self, i: int, split: str, *, detached: bool = False) -> SceneRecord:
        """Local scene ``i``; its arrays are views into the shard's columns, or with
        ``detached`` copies that own their memory (holding them keeps no shard alive)."""
        c = self.columns
        cut = np.ndarray.copy if detached else _view
        a0, a1 = int(self.agent_start[i]), int(self.agent_start[i + 1])
        l0, l1 = int(self.lane_start[i]), int(self.lane_start[i + 1])
        p0, p1 = int(self.apoint_offsets[a0]), int(self.apoint_offsets[a1])
        q0, q1 = int(self.lpoint_offsets[l0]), int(self.lpoint_offsets[l1])
        e_off = self.frame_edges[i].copy()
        e0 = int(self.edge_offsets[i])
        e1 = e0 + int(e_off[-1])
        return SceneRecord(
            scene_id=self.scene_ids[i],
            split=split,
            city=CITY_NAMES[int(c["city"][i])],
            origin_city_xy=c["origin_city_xy"][i].copy(),
            rotation_rad=float(c["rotation_rad"][i]),
            start_timestamp_s=float(c["start_timestamp_s"][i]),
            obs_time_s=c["obs_time_s"][i].copy(),
            agent_kind=cut(c["agent_kind"][a0:a1]),
            agent_track_id=tuple(self.track_ids[a0:a1]),
            agent_offsets=(self.apoint_offsets[a0 : a1 + 1] - p0).astype(np.int32),
            agent_xy=cut(c["agent_xy"][p0:p1]),
            agent_frame=cut(c["agent_frame"][p0:p1]),
            lane_id=cut(c["lane_id"][l0:l1]),
            lane_offsets=(self.lpoint_offsets[l0 : l1 + 1] - q0).astype(np.int32),
            lane_xy=cut(c["lane_xy"][q0:q1]),
            lane_turn=cut(c["lane_turn"][l0:l1]),
            lane_intersection=cut(c["lane_intersection"][l0:l1]),
            lane_traffic_control=cut(c["lane_traffic_control"][l0:l1]),
            lane_type=cut(c["lane_type"][l0:l1]),
            lane_left_mark=cut(c["lane_left_mark"][l0:l1]),
            lane_right_mark=cut(c["lane_right_mark"][l0:l1]),
            future_xy=c["future_xy"][i].copy(),
            edge_offsets=e_off,
            edge_src=cut(c["edge_src"][e0:e1]),
            edge_dst=cut(c["edge_dst"][e0:e1]),
            agent_object_type=cut(c["agent_object_type"][a0:a1]),
            agent_category=cut(c["agent_category"][a0:a1]),
        )

    def augmentation(self, i: int, variant: int) -> tuple[float, np.ndarray]:
        """(scale, (N, 2) offsets) of variant ``variant`` of local scene ``i``."""
        n0, n1 = int(self.node_start[i]), int(self.node_start[i + 1])
        scale = float(self.columns["aug_scale"][i, variant])
        return scale, self.columns["aug_offset"][n0:n1, variant]


@dataclass(frozen=True, kw_only=True)
class DecodedArrays:
    """What :func:`decode_arrays` got from a shard."""

    columns: dict[str, np.ndarray]
    """The arrays that decoded whole with the schema's dtype."""
    attrs: dict[str, Any]
    problems: tuple[str, ...]
    """One line per array that did not (``array 'x' ...``), or one for unreadable metadata."""


def decode_arrays(
    where: StoreLike, rel: str = "", names: Sequence[str] = tuple(ARRAYS)
) -> DecodedArrays:
    """Decode arrays ``names`` of the shard at ``rel`` of ``where``: their files read in one
    request and decoded by :func:`decode_files`, or, for any other layout or damage, one zarr
    call each.

    Each array is decoded on its own so that a failure names it; an array whose chunk file is
    missing is a problem too (zarr would return its fill value, zeros, without a word).
    """
    store = as_store(where)
    present = store.files(rel)
    wanted = {"zarr.json", *(f"{n}/zarr.json" for n in names)}
    files = [f for f in present if f in wanted or (f.split("/", 1)[0] in names and "/c/" in f)]
    try:
        direct = decode_files(store.read_many(rel, files), names)
    except OSError:
        direct = None
    if direct is not None:
        return DecodedArrays(columns=direct[0], attrs=direct[1], problems=())
    import zarr  # the general path only: the direct one needs no zarr (~0.3 s to import)

    try:
        group = store.open_group(rel)
        attrs = dict(group.attrs)
    except Exception as exc:  # zarr raises many types for damaged stores
        problem = f"group metadata unreadable ({type(exc).__name__}: {exc})"
        return DecodedArrays(columns={}, attrs={}, problems=(problem,))
    columns: dict[str, np.ndarray] = {}
    problems: list[str] = []
    for name in names:
        want = ARRAYS[name]["dtype"]
        try:
            node = group[name]
            if not isinstance(node, zarr.Array):
                raise TypeError("a group, not an array")
            data = np.asarray(node[...])
        except Exception as exc:
            problems.append(f"array {name!r} cannot be decoded ({type(exc).__name__}: {exc})")
            continue
        chunk = _chunk_key(name, data.ndim)
        if str(data.dtype) != want:
            problems.append(f"array {name!r} has dtype {data.dtype}; expected {want}")
        elif data.size and chunk not in present:
            problems.append(f"array {name!r} chunk file missing (would read as zeros)")
        else:
            columns[name] = data
    return DecodedArrays(columns=columns, attrs=attrs, problems=tuple(problems))


def _one_chunk(meta: Mapping[str, Any], dtype: np.dtype) -> tuple[int, ...] | None:
    """The shape of an array whose metadata is what :func:`write_shard` writes (one chunk,
    C order, little-endian bytes then blosc), or None for any other layout."""
    shape = tuple(int(n) for n in meta.get("shape", ()))
    codecs = meta.get("codecs") or [{}]
    if (
        meta.get("zarr_format") != 3
        or meta.get("node_type") != "array"
        or meta.get("data_type") != dtype.name
        or meta.get("storage_transformers", [])
        or meta.get("chunk_grid") != {"name": "regular", "configuration": {
            "chunk_shape": [max(1, n) for n in shape]}}
        or meta.get("chunk_key_encoding") != {"name": "default", "configuration": {
            "separator": "/"}}
        or [c.get("name") for c in codecs] != ["bytes", "blosc"]
        or codecs[0].get("configuration", {}).get("endian", "little") != "little"
    ):  # fmt: skip
        return None
    return shape


def _blosc_sizes(chunk: bytes) -> tuple[int, int] | None:
    """(uncompressed, compressed) sizes from a blosc chunk's 16-byte header (bytes 4-7 and
    12-15, little-endian), or None when it is too short to have one."""
    if len(chunk) < 16:
        return None
    return int.from_bytes(chunk[4:8], "little"), int.from_bytes(chunk[12:16], "little")


def decode_files(
    files: Mapping[str, bytes], names: Sequence[str] = tuple(ARRAYS)
) -> tuple[dict[str, np.ndarray], dict[str, Any]] | None:
    """(columns, attributes) from a shard's file bytes (paths relative to the shard), decoded
    with blosc directly; ``None`` when any array is not laid out as :func:`write_shard` writes
    it or does not decode to its size (then :func:`decode_arrays` says what is wrong).
    The values equal zarr's (a test); the reader uses this on the bytes it has checksummed."""
    try:
        attrs = dict(json.loads(files["zarr.json"])["attributes"])
        columns: dict[str, np.ndarray] = {}
        for name in names:
            dtype = np.dtype(ARRAYS[name]["dtype"]).newbyteorder("<")
            shape = _one_chunk(json.loads(files[f"{name}/zarr.json"]), dtype)
            if shape is None:
                return None
            out = np.empty(shape, dtype)
            if out.size:
                chunk = files.get(_chunk_key(name, len(shape)))
                if chunk is None or _blosc_sizes(chunk) != (out.nbytes, len(chunk)):
                    return None  # blosc would fill a larger buffer in part, without a word
                with _blosc_in_this_thread():
                    Blosc().decode(chunk, out=out)
            columns[name] = out
    except (KeyError, TypeError, ValueError, RuntimeError):  # damaged bytes: the general path
        return None
    return columns, attrs


def read_columns(
    where: StoreLike, rel: str = "", names: Sequence[str] = tuple(ARRAYS)
) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """(columns, attributes) of a shard: :func:`decode_arrays`, or a
    :class:`CorruptShardError` naming the first array that failed."""
    decoded = decode_arrays(where, rel, names)
    if decoded.problems:
        raise CorruptShardError(
            f"cannot decode shard ({decoded.problems[0]}); run `ftgn-prep verify`",
            path=as_store(where).where(rel),
        )
    return decoded.columns, decoded.attrs


def read_shard(where: StoreLike, rel: str = "") -> ShardData:
    """Decode every array of the shard at ``rel`` of ``where`` (a store, path or URL)."""
    return shard_data(*read_columns(where, rel))


def shard_data(columns: dict[str, np.ndarray], attrs: dict[str, Any]) -> ShardData:
    """A :class:`ShardData` over decoded or sliced columns; the offsets come from the counts."""
    agents = columns["scene_num_agents"].astype(np.int64)
    lanes = columns["scene_num_lanes"].astype(np.int64)
    return ShardData(
        columns=columns,
        attrs=attrs,
        scene_ids=untext(columns["scene_id"]),
        track_ids=untext(columns["agent_track_id"]),
        agent_start=_offsets(agents),
        lane_start=_offsets(lanes),
        apoint_offsets=_offsets(columns["agent_num_points"].astype(np.int64)),
        lpoint_offsets=_offsets(columns["lane_num_points"].astype(np.int64)),
        edge_offsets=_offsets(columns["frame_num_edges"].astype(np.int64).sum(axis=1)),
        node_start=_offsets(agents + lanes),
        frame_edges=_frame_offsets(columns["frame_num_edges"]),
    )


def _frame_offsets(per_frame: np.ndarray) -> np.ndarray:
    """(scenes, frames + 1) int32 running sums of each scene's per-frame edge counts."""
    out = np.zeros((per_frame.shape[0], per_frame.shape[1] + 1), np.int32)
    np.cumsum(per_frame, axis=1, out=out[:, 1:])
    return out
