"""The regression head for Table 1 rows 1-5 (FTGN_SPEC §6.2; not in the official code).

A DenseTNT-style multi-output decoder on the enhanced agent feature:
``ResCatDecoder(H, 3H -> K * T * 2 + K)(a)`` -> K absolute trajectories (scene frame) and K logits.
"""

from __future__ import annotations

from torch import Tensor, nn

from ftgn.modeling.model.layers import ResCatDecoder
from ftgn.modeling.model.model_config import ModelConfig


class RegressionHead(nn.Module):
    """a (B, 3H) -> trajectories (B, K, T, 2), logits (B, K)."""

    def __init__(self, config: ModelConfig) -> None:
        super().__init__()
        h, k, t = config.hidden, config.num_modes, config.future_steps
        self.num_modes, self.future_steps = k, t
        self.decoder = ResCatDecoder(h, 3 * h, k * t * 2 + k)

    def forward(self, a: Tensor) -> tuple[Tensor, Tensor]:
        b, k, t = a.shape[0], self.num_modes, self.future_steps
        out = self.decoder(a)
        return out[:, : k * t * 2].reshape(b, k, t, 2), out[:, k * t * 2 :]
