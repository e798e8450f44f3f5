"""A shard read back: :func:`decode_arrays` is the one decoder of ``verify``, ``stats`` and the
indexer (``stats`` asks for the few arrays it needs; ``verify`` gets every failing array named); the
reader decodes the file bytes that it has just checksummed. Both go through :func:`decode_files`
(blosc on the chunks, :func:`~ftgn.pipeline.cache.store.zarr_v3.decode_group`) for a shard laid out
as :func:`~ftgn.pipeline.cache.store.shard_layout.write_shard` writes it, and through zarr for any
other layout or damage, which names what is wrong; zarr is imported only then.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ftgn.errors import CorruptShardError
from ftgn.pipeline.cache.store.backends import StoreLike, as_store
from ftgn.pipeline.cache.store.shard_layout import ARRAYS, CITY_NAMES, schema_dtype, untext
from ftgn.pipeline.cache.store.zarr_v3 import chunk_key, decode_group
from ftgn.pipeline.records import SceneRecord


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
        chunk = chunk_key(name, data.ndim)
        if str(data.dtype) != want:
            problems.append(f"array {name!r} has dtype {data.dtype}; expected {want}")
        elif data.size and chunk not in present:
            problems.append(f"array {name!r} chunk file missing (would read as zeros)")
        else:
            columns[name] = data
    return DecodedArrays(columns=columns, attrs=attrs, problems=tuple(problems))


def decode_files(
    files: Mapping[str, bytes], names: Sequence[str] = tuple(ARRAYS)
) -> tuple[dict[str, np.ndarray], dict[str, Any]] | None:
    """(columns, attributes) from a shard's file bytes (paths relative to the shard), decoded
    with blosc directly; ``None`` when any array is not laid out as ``write_shard`` writes it
    or does not decode to its size (then :func:`decode_arrays` says what is wrong). The values
    equal zarr's (a test); the reader uses this on the bytes it has checksummed."""
    return decode_group(files, {name: schema_dtype(name) for name in names})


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


def _offsets(counts: np.ndarray) -> np.ndarray:
    out = np.zeros(counts.shape[0] + 1, np.int64)
    np.cumsum(counts, out=out[1:])
    return out
