"""The batch the model takes: padded tensors with masks, made by ``collate``.

Layout (B scenes, N = max nodes, P = polylines of the batch, V = 19 vector slots, C = compact
vector columns, S = ceil(obs_steps / time_split_size) temporal steps, T = future steps):
every polyline is one node; polyline p of the batch is node ``polyline_node[p]`` of scene
``polyline_scene[p]``; nodes are agents first (AGENT = 0), then lanes.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from functools import cached_property
from typing import Any

import torch
from torch import Tensor


@dataclass(frozen=True, eq=False)
class Batch:
    """Padded tensors of B scenes. Index tensors are int64 but for the shipped edges (int16
    nodes, as in the scene records, and int32 counts), masks bool."""

    agent_vectors: Tensor
    """(Ra, |AGENT_BLOCK|) float32: the agent columns of every agent polyline's vectors, in
    polyline order (an agent vector's other columns are zero)."""
    lane_vectors: Tensor
    """(Rl, |LANE_BLOCK| (+ 6 lane attributes)) float32: the lane columns of every lane
    polyline's vectors, in polyline order; :attr:`vectors` is the padded form of both."""
    vector_counts: Tensor
    """(P,) int64 vectors of each polyline (1 .. max_vectors)."""
    max_vectors: int
    """V: vector slots per polyline in the padded form (``ModelConfig.max_vectors``)."""
    polyline_scene: Tensor
    """(P,) scene index b of each polyline."""
    polyline_node: Tensor
    """(P,) node index n (within its scene) of each polyline."""
    node_mask: Tensor
    """(B, N) bool: valid nodes."""
    agent_mask: Tensor
    """(B, N) bool: agent nodes (0 .. A_b - 1)."""
    lane_mask: Tensor
    """(B, N) bool: lane nodes (A_b .. N_b - 1)."""
    num_agents: Tensor
    """(B,) A_b."""
    num_nodes: Tensor
    """(B,) N_b."""
    edge_nodes: Tensor
    """(2, E) int16 nodes (i, j), i <= j, of each edge of each frame, scene after scene and
    frame after frame (an edge of several frames of one step repeats); :attr:`edge_index`
    adds each edge's scene and step, :attr:`adjacency` is the dense form."""
    edge_counts: Tensor
    """(B, S) int32 edges of each step of each scene (its frames' edges together)."""
    step_time_s: Tensor
    """(B, S) float32 relative time (s) of the first frame of each step."""
    future_xy: Tensor
    """(B, T, 2) float32 AGENT future (m, scene frame); zeros where ``has_future`` is False."""
    has_future: Tensor
    """(B,) bool."""
    origin_city_xy: Tensor
    """(B, 2) float64 city position of the scene origin."""
    rotation_rad: Tensor
    """(B,) float64 alpha: scene_xy = R(alpha) (city_xy - origin)."""
    variant: Tensor
    """(B,) augmentation variant."""
    scene_ids: tuple[str, ...]

    @cached_property
    def vector_mask(self) -> Tensor:
        """(P, V) bool: valid vector slots (the first ``vector_counts`` of each polyline)."""
        slots = torch.arange(self.max_vectors, device=self.vector_counts.device)
        return slots < self.vector_counts[:, None]

    @cached_property
    def vectors(self) -> Tensor:
        """(P, V, C) float32 compact vector features, valid slots first, zeros elsewhere. Made
        where the batch is used, on its device, from the agent and lane blocks (made once per
        batch, then kept): the loader ships ~20% of a dense batch's (P, V, C) floats."""
        mask = self.vector_mask
        agent = self.is_agent_polyline[:, None]
        a, lanes = self.agent_vectors.shape[1], self.lane_vectors.shape[1]
        out = self.agent_vectors.new_zeros((*mask.shape, a + lanes))
        out[..., :a][mask & agent] = self.agent_vectors  # valid slots in (polyline, slot) order
        out[..., a:][mask & ~agent] = self.lane_vectors
        return out

    @cached_property
    def edge_index(self) -> Tensor:
        """(4, E) int64: scene b, step s and nodes (i, j) of every edge of :attr:`edge_nodes`.
        Made where it is used: the scene and step of an edge are implied by
        :attr:`edge_counts`, so a loader worker ships 4 bytes an edge instead of 32."""
        b, s = self.edge_counts.shape
        device = self.edge_counts.device
        scene_step = torch.repeat_interleave(
            torch.arange(b * s, device=device), self.edge_counts.reshape(-1).long()
        )
        return torch.cat([torch.stack([scene_step // s, scene_step % s]), self.edge_nodes.long()])

    @property
    def is_agent_polyline(self) -> Tensor:
        """(P,) bool: the polyline is an agent's (its node comes before its scene's lanes)."""
        return self.polyline_node < self.num_agents[self.polyline_scene]

    @property
    def step_mask(self) -> Tensor:
        """(B, S, N, N) bool temporal attention mask: a node's adjacency row, or the scene's
        valid nodes when the row is empty (canonical padding, FTGN_SPEC §2.13); padded rows
        likewise. Derived where it is used, on the batch's device: a dense batch's two
        (B, S, N, N) masks were a third of collate's time and half the bytes it shipped."""
        adjacency = self.adjacency  # a new tensor: ours to update in place
        b, s, i, j = self.edge_index
        steps, n = adjacency.shape[1], adjacency.shape[2]
        # The rows with an edge, from the edges (not a pass over the dense array).
        has_edge = torch.zeros(adjacency.shape[:3].numel(), dtype=torch.bool, device=b.device)
        row = (b * steps + s) * n
        has_edge[row + i] = True
        has_edge[row + j] = True
        empty = ~has_edge.view(*adjacency.shape[:3], 1)
        return adjacency.logical_or_(empty & self.node_mask[:, None, None, :])

    @property
    def adjacency(self) -> Tensor:
        """(B, S, N, N) bool symmetric: union of the edges of frames s*S .. s*S + S - 1. Made
        from the edges where it is used, on the batch's device: the loader ships 4 bytes an
        edge instead of B*S*N*N (28 MB for a dense batch of 64)."""
        b, s, i, j = self.edge_index
        n = self.max_nodes
        shape = (self.batch_size, self.step_time_s.shape[1], n, n)
        adjacency = torch.zeros(shape, dtype=torch.bool, device=self.edge_index.device)
        row = (b * shape[1] + s) * n
        flat = adjacency.view(-1)  # flat indices: several times faster than 4 index tensors
        flat[(row + i) * n + j] = True
        flat[(row + j) * n + i] = True
        return adjacency

    @property
    def batch_size(self) -> int:
        """B, the scenes in the batch."""
        return int(self.node_mask.shape[0])

    @property
    def max_nodes(self) -> int:
        """N, the node count every scene is padded to."""
        return int(self.node_mask.shape[1])

    def in_shared_memory(self) -> Batch:
        """The same batch with every tensor a view into one shared-memory block: a DataLoader
        worker then hands it over as one file descriptor instead of one shared-memory file,
        mapping and page-fault pass per tensor (~0.4 ms each, 17 a batch; half the time it
        took to move a dense batch)."""
        tensors = {
            f.name: getattr(self, f.name)
            for f in dataclasses.fields(self)
            if isinstance(getattr(self, f.name), Tensor)
        }
        sizes = [-(-t.numel() * t.element_size() // 64) * 64 for t in tensors.values()]
        # Made in shared memory: share_memory_() on a private block would copy it there.
        block = torch.UntypedStorage._new_shared(sum(sizes))  # type: ignore[no-untyped-call]
        moved: dict[str, Any] = {}
        offset = 0
        for (name, t), size in zip(tensors.items(), sizes, strict=True):
            flat = torch.empty(0, dtype=t.dtype).set_(
                block, offset // t.element_size(), (t.numel(),), (1,)
            )
            moved[name] = flat.view(t.shape).copy_(t)
            offset += size
        return dataclasses.replace(self, **moved)

    def to(self, device: torch.device | str | None = None, *, dtype: torch.dtype | None = None
           ) -> Batch:  # fmt: skip
        """The same batch with every tensor on ``device`` and, with ``dtype``, every float32
        tensor (the model's inputs) in ``dtype``; the float64 transform stays float64. Returns
        ``self`` when nothing moves."""
        moved: dict[str, Any] = {}
        for f in dataclasses.fields(self):
            t = getattr(self, f.name)
            if not isinstance(t, Tensor):
                continue
            cast = dtype if dtype is not None and t.dtype == torch.float32 else None
            if (device is not None and t.device != torch.device(device)) or cast is not None:
                moved[f.name] = t.to(device=device, dtype=cast)
        return dataclasses.replace(self, **moved) if moved else self

    def _edges_of(self, scenes: Tensor) -> Tensor:
        """The edge nodes of ``scenes``, in that order (each scene's edges kept in order)."""
        per_scene = self.edge_counts.sum(dim=1)
        first = torch.cumsum(per_scene, 0) - per_scene
        wanted = per_scene[scenes]
        # Edge k of the result is edge (k - start of its scene in the result) of that scene.
        start = torch.repeat_interleave(first[scenes] - (torch.cumsum(wanted, 0) - wanted), wanted)
        return self.edge_nodes[:, torch.arange(start.shape[0], device=start.device) + start]

    def subset(self, scenes: Tensor) -> Batch:
        """The batch of scenes ``scenes`` (int64 (B',), in that order), re-padded to their
        largest node count."""
        n = int(self.num_nodes[scenes].max())
        device = self.num_nodes.device
        remap = torch.full((self.batch_size,), -1, dtype=torch.int64, device=device)
        remap[scenes] = torch.arange(scenes.shape[0], device=device)
        new_scene = remap[self.polyline_scene]
        keep = (new_scene >= 0).nonzero().squeeze(1)
        keep = keep[torch.argsort(new_scene[keep], stable=True)]  # grouped by new scene order
        vectors, valid = self.vectors[keep], self.vector_mask[keep]
        agent = self.is_agent_polyline[keep][:, None]
        a = self.agent_vectors.shape[1]
        return Batch(
            agent_vectors=vectors[..., :a][valid & agent],
            lane_vectors=vectors[..., a:][valid & ~agent],
            vector_counts=self.vector_counts[keep],
            max_vectors=self.max_vectors,
            polyline_scene=new_scene[keep],
            polyline_node=self.polyline_node[keep],
            node_mask=self.node_mask[scenes, :n],
            agent_mask=self.agent_mask[scenes, :n],
            lane_mask=self.lane_mask[scenes, :n],
            num_agents=self.num_agents[scenes],
            num_nodes=self.num_nodes[scenes],
            edge_nodes=self._edges_of(scenes),
            edge_counts=self.edge_counts[scenes],
            step_time_s=self.step_time_s[scenes],
            future_xy=self.future_xy[scenes],
            has_future=self.has_future[scenes],
            origin_city_xy=self.origin_city_xy[scenes],
            rotation_rad=self.rotation_rad[scenes],
            variant=self.variant[scenes],
            scene_ids=tuple(self.scene_ids[i] for i in scenes.tolist()),
        )
