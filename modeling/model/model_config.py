"""The model's one frozen configuration record and the presets of the paper's Table 1.

FTGN_SPEC §2 (forward pass), §6.1 (parameter counts), §6.2 (Table 1 rows -> switches).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

from ftgn.errors import ConfigError
from ftgn.pipeline.config import AV1_FUTURE_STEPS, AV1_OBS_STEPS

EndpointSource = Literal["both", "agent", "context"]


@dataclass(frozen=True, kw_only=True)
class ModelConfig:
    """Every width, count and switch of FTGN. Defaults = the README model (Table 1 row 7)."""

    hidden: int = 128
    """H: node feature width; subgraph and head widths scale with it (H/2, 2H, 3H, ...)."""
    obs_steps: int = AV1_OBS_STEPS
    """Observed frames per scene; a track has at most obs_steps - 1 vectors."""
    future_steps: int = AV1_FUTURE_STEPS
    """Predicted frames; both must match the cache's scenes (``ftgn train`` takes them from it)."""
    num_modes: int = 6
    """K: predicted trajectories per scene."""
    time_split_size: int = 2
    """S: observed frames merged into one temporal-graph step (ceil(obs_steps / S) steps)."""
    tg: bool = True
    """Temporal graph on (off = Table 1 row 1, the static VectorNet "no-TG" variant, §6.2)."""
    tg_residual: bool = False
    """``X <- LN(X + DualAttn_TG(X, A_s))`` (LayerNorm without parameters) instead of the
    official ``X <- DualAttn_TG(X, A_s)``. Ten attention steps without a residual smooth every
    node of a scene into nearly the same vector (rank collapse), so the lanes and agents of X_T
    that the cross attentions, the map pool and the goal heads read carry almost nothing; the
    residual keeps them apart and the norm keeps their scale from growing step by step."""
    fuse_time: bool = True
    """Add g1((X + phi(t)) * agent_mask) before each temporal attention (§2.4 step 3)."""
    seq_memory: bool = True
    """Sequential memory: GRU over the AGENT's temporal features."""
    scene_memory: bool = True
    """Scene memory: GRU over Phi_mem(X_s) at every step (m_0 = Phi_mem(X^VN) either way)."""
    goal_pred: bool = True
    """Goal heads (§2.7-2.10); off = the regression head of §6.2."""
    goal_loss: bool = True
    """SmoothL1 on the best refined goal (lambda2 = 1); off = lambda2 = 0."""
    endpoint_source: EndpointSource = "both"
    """Which feature proposes the K goals: map + agent halves, agent only, or map context only."""
    temperature: float = 0.3
    temperature_validation: bool = True
    """True: raw logits in training, logits / T in eval. False: logits / T in both."""
    padding: Literal["canonical"] = "canonical"
    """Padding semantics (§2.13): a scene's outputs do not depend on the rest of its batch."""
    size_buckets: int = 4
    """Performance only: run a batch as up to this many sub-batches of similar node counts
    (outputs unchanged under canonical padding, up to float rounding); 1 = one padded batch."""
    lane_attributes: bool = False
    """Also feed each lane vector its Argoverse 2 lane attributes (bike / bus lane, solid /
    yellow left and right marks) in 6 columns that are zero in the official 128-wide row
    (``pipeline.vectors.LANE_ATTRIBUTE_LAYOUT``); same parameters. Off: the official inputs."""
    key_bias: bool = True
    """Hold the self-attention key biases that the official code creates but never uses (640
    parameters); keeps the parameter count (1,859,587) and state-dict layout of the spec."""

    def __post_init__(self) -> None:
        if self.hidden < 2 or self.hidden % 2:
            raise ConfigError("hidden must be an even number >= 2", field="hidden")
        for name in ("obs_steps", "future_steps", "num_modes", "time_split_size", "size_buckets"):
            if getattr(self, name) < 1:
                raise ConfigError(f"{name} must be >= 1", field=name)
        if self.obs_steps < 2:
            raise ConfigError("obs_steps must be >= 2", field="obs_steps")
        if self.endpoint_source not in ("both", "agent", "context"):
            raise ConfigError(
                f"endpoint_source must be both, agent or context, got {self.endpoint_source!r}",
                field="endpoint_source",
            )
        if self.endpoint_source == "both" and self.num_modes % 2:
            raise ConfigError("endpoint_source=both needs an even num_modes", field="num_modes")
        if self.padding != "canonical":
            raise ConfigError(
                f"only canonical padding is implemented, got {self.padding!r}", field="padding"
            )
        if self.temperature <= 0:
            raise ConfigError("temperature must be > 0", field="temperature")
        if not self.tg and (self.seq_memory or self.scene_memory):
            raise ConfigError(
                "seq_memory and scene_memory need the temporal graph (tg=True)", field="tg"
            )
        if self.goal_loss and not self.goal_pred:
            raise ConfigError("goal_loss needs goal_pred", field="goal_loss")

    @property
    def max_vectors(self) -> int:
        """V: vector slots per polyline (19); shorter polylines are padded to it."""
        return self.obs_steps - 1

    @property
    def num_time_steps(self) -> int:
        """Temporal-graph steps: ceil(obs_steps / time_split_size)."""
        return math.ceil(self.obs_steps / self.time_split_size)

    @property
    def fuser_in(self) -> int:
        """Width of [X_T[:,0] (if tg), G[:,0], m_T (if scene), h_seq (if seq)]."""
        return self.hidden * (int(self.tg) + 1 + int(self.scene_memory) + int(self.seq_memory))

    @classmethod
    def table1_row(cls, row: int) -> ModelConfig:
        """The preset of the paper's Table 1 row 1..7 (FTGN_SPEC §6.2)."""
        if row not in TABLE1_ROWS:
            raise ConfigError(f"Table 1 has rows 1..7, got {row}", field="row")
        return TABLE1_ROWS[row]


TABLE1_ROWS: dict[int, ModelConfig] = {
    1: ModelConfig(
        tg=False, seq_memory=False, scene_memory=False, goal_pred=False, goal_loss=False
    ),
    2: ModelConfig(seq_memory=False, scene_memory=False, goal_pred=False, goal_loss=False),
    3: ModelConfig(scene_memory=False, goal_pred=False, goal_loss=False),
    4: ModelConfig(seq_memory=False, goal_pred=False, goal_loss=False),
    5: ModelConfig(goal_pred=False, goal_loss=False),
    6: ModelConfig(goal_loss=False),
    7: ModelConfig(),
}
"""Table 1 row -> config: 1 no TG, 2 TG, 3 +Seq, 4 +Scene, 5 +both (regression head),
6 + goal prediction, 7 + goal loss (the full model)."""
