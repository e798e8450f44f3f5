"""The step counts and sampling rate of a cache's scenes, read from its manifest.

They are the data's, not the model's: a model's ``obs_steps`` / ``future_steps`` must match them
(collate refuses a scene that does not), and a baseline forecasts the split's own horizon
(Argoverse 1: 20 + 30 steps, Argoverse 2: 50 + 60, both at 10 Hz).
"""

from __future__ import annotations

from dataclasses import dataclass

from ftgn.pipeline.cache.read.split_reader import CacheSplit
from ftgn.pipeline.config import FRAME_RATE_HZ


@dataclass(frozen=True, kw_only=True)
class SceneSteps:
    obs_steps: int
    future_steps: int
    """Ground-truth steps after the observation window (the metrics' horizon)."""
    frame_rate_hz: float = FRAME_RATE_HZ

    @property
    def dt_s(self) -> float:
        """Seconds between two steps."""
        return 1.0 / self.frame_rate_hz


def scene_steps(cache: CacheSplit) -> SceneSteps:
    """The steps of ``cache``'s scenes, from the scene config its manifest records."""
    scene = cache.config.scene
    return SceneSteps(
        obs_steps=scene.obs_steps, future_steps=scene.future_steps,
        frame_rate_hz=scene.frame_rate_hz,
    )  # fmt: skip
