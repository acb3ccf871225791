"""Exploration noise of the full variant: Gaussian, plus now and then a jump anywhere.

TD3 is off-policy, so how it explores is free. With the waypoint action a critic fitted
only near the actor's choices can believe in a good hover point where it has no data (the
box corners, in practice), and the actor, following that critic's gradient, flies there.
So besides the Gaussian noise of std ``sigma``, each step of each copy has probability
``jump`` of adding ``U(-2, 2)`` per component instead (then clipped to [-1, 1] by SB3:
a waypoint anywhere in the box, the faces and corners included), which keeps data on
every part of the box in the replay buffer. The draws come from a seeded generator.
"""

from __future__ import annotations

import numpy as np
from stable_baselines3.common.noise import ActionNoise


class JumpNoise(ActionNoise):
    """Gaussian noise (std ``sigma``) with probability ``1 - jump``, else ``U(-2, 2)``."""

    def __init__(self, dim: int, sigma: float, jump: float, seed: int | list[int]):
        super().__init__()
        self.dim, self.sigma, self.jump = int(dim), float(sigma), float(jump)
        self._rng = np.random.default_rng(seed)

    def __call__(self) -> np.ndarray:
        if self.jump > 0 and self._rng.random() < self.jump:
            return self._rng.uniform(-2.0, 2.0, self.dim)
        return self._rng.normal(0.0, self.sigma, self.dim)

    def reset(self) -> None:
        pass

    def __repr__(self) -> str:
        return f"JumpNoise(sigma={self.sigma}, jump={self.jump})"
