"""FTGN: VectorNet -> temporal graph + memories -> agent/map features -> goal or regression head.

Read top to bottom with FTGN_SPEC §2. Every stage runs on a whole padded (sub-)batch at once
(no loop over scenes) under canonical padding semantics (§2.13): a scene's outputs do not depend
on the rest of its batch, so a batch may run as a few size buckets (:mod:`.buckets`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import torch
from torch import Tensor, nn

from ftgn.modeling.model.buckets import inverse_order, size_buckets
from ftgn.modeling.model.context import AgentContext
from ftgn.modeling.model.goals import GoalHead
from ftgn.modeling.model.heads import RegressionHead
from ftgn.modeling.model.losses import ftgn_loss
from ftgn.modeling.model.memory import SceneMemoryEncoder
from ftgn.modeling.model.model_config import ModelConfig
from ftgn.modeling.model.output import ModelOutput, mode_probabilities
from ftgn.modeling.model.temporal import NodeIndex, TemporalGraph
from ftgn.modeling.model.vectornet import VectorNet

if TYPE_CHECKING:
    from ftgn.modeling.batch import Batch


class FTGN(nn.Module):
    """The full model; which parts run is decided by the config's switches."""

    def __init__(self, config: ModelConfig) -> None:
        super().__init__()
        h = config.hidden
        self.config = config
        self.vectornet = VectorNet(
            h, key_bias=config.key_bias, lane_attributes=config.lane_attributes
        )
        self.memory = SceneMemoryEncoder(h, key_bias=config.key_bias)
        self.temporal = TemporalGraph(config)
        self.context = AgentContext(config)
        self.head: GoalHead | RegressionHead = (
            GoalHead(config) if config.goal_pred else RegressionHead(config)
        )

    def recompute_memory(self, enabled: bool = True) -> FTGN:
        """Recompute the scene-memory encoder in backward instead of holding its activations
        (activation checkpointing). It runs 11 times a step and holds ~60% of what a step keeps
        for backward (a dense batch of 64: 1.2 of 2.0 GB); recomputing it repeats its forward
        (that batch's step: 18-21% more time). The outputs and gradients are the same bits.
        Returns self."""
        self.memory.recompute = enabled
        return self

    @staticmethod
    def node_index(batch: Batch) -> NodeIndex:
        """Where each of the batch's nodes sits in the padded (B, N) layout."""
        rows = batch.agent_mask.reshape(-1).nonzero().squeeze(1)
        return NodeIndex(
            node_mask=batch.node_mask,
            key_mask=batch.node_mask[:, None, None, :],
            agent_rows=rows,
            agent_scene=rows // batch.max_nodes,
        )

    @property
    def dtype(self) -> torch.dtype:
        """The parameters' float type: float32, or float64 for runs that must give the same
        bits on every CPU (:attr:`TrainConfig.precision` ``fp64``)."""
        return next(self.parameters()).dtype

    def forward(self, batch: Batch) -> ModelOutput:
        """All outputs in batch order; the batch runs as size buckets (see :mod:`.buckets`).
        The batch's float32 inputs are cast to the model's :attr:`dtype` first."""
        batch = batch.to(dtype=self.dtype)
        groups = size_buckets(batch.num_nodes, self.config.size_buckets, self.config.hidden)
        if len(groups) == 1:
            return self._forward(batch)
        parts = [self._forward(batch.subset(g)) for g in groups]
        inv = inverse_order(groups)

        def merge(name: str) -> Tensor:
            return torch.cat([getattr(p, name) for p in parts])[inv]

        return ModelOutput(
            trajectories=merge("trajectories"),
            logits=merge("logits"),
            probabilities=merge("probabilities"),
            goals=merge("goals"),
            proposals=merge("proposals") if parts[0].proposals is not None else None,
        )

    def static_features(self, batch: Batch) -> tuple[Tensor, NodeIndex]:
        """X^VN (B, N, H), the VectorNet encoding of a padded (sub-)batch, and its node index."""
        b, n = batch.node_mask.shape
        index = self.node_index(batch)
        slot = batch.polyline_scene * n + batch.polyline_node
        return self.vectornet(batch.vectors, batch.vector_mask, slot, b * n, index.key_mask), index

    def _forward(self, batch: Batch) -> ModelOutput:
        """The model on one padded (sub-)batch."""
        cfg = self.config
        g, index = self.static_features(batch)
        need_m = cfg.goal_pred  # the map feature uses m_T (m_0 without scene memory)
        if cfg.tg:
            state = self.temporal(g, batch.step_mask, batch.step_time_s, index, self.memory, need_m)
            x_t, h_seq, m = state.x, state.h_seq, state.m
        else:
            x_t, h_seq = g, None
            m = self.memory(g, index.key_mask, batch.node_mask) if need_m else None
        a = self.context.agent_feature(x_t, g, m, h_seq, batch.node_mask, batch.lane_mask)
        if isinstance(self.head, GoalHead):
            assert m is not None
            f_map = self.context.map_feature(x_t, m, batch.lane_mask)
            goal = self.head(a, f_map, x_t, batch.node_mask)
            return self._output(goal.trajectories, goal.logits, goal.goals, goal.proposals)
        trajectories, logits = self.head(a)
        return self._output(trajectories, logits, trajectories[:, :, -1], None)

    def _output(
        self, trajectories: Tensor, logits: Tensor, goals: Tensor, proposals: Tensor | None
    ) -> ModelOutput:
        probabilities = mode_probabilities(logits, self.config, training=self.training)
        return ModelOutput(trajectories, logits, probabilities, goals, proposals)

    def loss(self, batch: Batch, output: ModelOutput) -> dict[str, Tensor]:
        """Loss terms and their sum ``total`` (FTGN_SPEC §3.1); see :mod:`.losses`."""
        return ftgn_loss(output, batch.to(dtype=self.dtype), self.config)


def build_model(config: ModelConfig, dtype: torch.dtype | None = None) -> FTGN:
    """The model of ``config``, its weights drawn in ``dtype`` (default: torch's, float32).

    A float64 model is drawn in float64, not drawn in float32 and widened: float32 draws
    (``uniform_``'s scaling) round differently in torch's vectorized and scalar kernels by an
    ulp, and 200 training steps grow that to a few percent of minFDE; float64 draws differ by
    1e-17 at most, which stays near 1e-11."""
    if dtype is None:
        return FTGN(config)
    previous = torch.get_default_dtype()
    torch.set_default_dtype(dtype)
    try:
        return FTGN(config)
    finally:
        torch.set_default_dtype(previous)


def count_parameters(model: nn.Module) -> int:
    """Trainable parameters of ``model`` (``ftgn info`` prints them per module)."""
    return sum(p.numel() for p in model.parameters())
