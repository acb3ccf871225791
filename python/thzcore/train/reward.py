"""Reward shifts for the critic.

The paper's reward ``-ln P_out`` is about 2.3 per step everywhere (P_out ~ 0.1)
while positions differ by a few tenths. With Adam at 1e-4 the critic spends the
paper's whole budget (1500 updates) learning the level ``r / (1 - gamma) ~ 23``
and its action gradient, which drives the actor, is noise. Adding a constant to
every reward of an episode and no other change makes the critic learn differences
from the first update. A constant shift of every reward shifts every Q-value by
the same amount (the episodes are truncated, not terminated, so TD3 bootstraps
through their ends), so the optimal policy is unchanged. The recorded and reported
episode rewards stay the paper's (docs/model.md#learning).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from ..outage import reward_of


class ShiftedReward(gym.Wrapper[np.ndarray, np.ndarray, np.ndarray, np.ndarray]):
    """Learns on ``r + shift``; ``info["paper_reward"]`` keeps the paper's reward.

    ``shift``: a constant, e.g. ``ln P_out,th`` (the full variant: 0 at the QoS bound,
    so the critic starts near its targets), or None for minus the reward at the
    episode's start point (the paper variant: a constant per topology).
    """

    def __init__(self, env: gym.Env[np.ndarray, np.ndarray], shift: float | None = None) -> None:
        super().__init__(env)
        self.fixed_shift = shift
        self.shift = 0.0 if shift is None else shift

    def reset(self, **kwargs: Any) -> tuple[np.ndarray, dict[str, Any]]:
        obs, info = self.env.reset(**kwargs)
        if self.fixed_shift is None:
            self.shift = -reward_of(info["outage"])
        return obs, info

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        info["paper_reward"] = float(reward)
        return obs, float(reward) + self.shift, terminated, truncated, info
