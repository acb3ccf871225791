"""Reward centring for the critic.

The paper's reward ``-ln P_out`` is about 2.3 per step everywhere (P_out ~ 0.1)
while positions differ by a few tenths. With Adam at 1e-4 the critic spends the
paper's whole budget (1500 updates) learning the level ``r / (1 - gamma) ~ 23``
and its action gradient, which drives the actor, is noise. Subtracting the reward
of the episode's start point (a constant per topology) and no other change makes
the critic learn differences from the first update. A constant shift of every
reward shifts every Q-value by the same amount (the episodes are truncated, not
terminated, so TD3 bootstraps through their ends), so the optimal policy is
unchanged. The recorded and reported episode rewards stay the paper's.
"""

from __future__ import annotations

import math

import gymnasium as gym

from ..envs._common import P_FLOOR


def reward_at(outage: float) -> float:
    return -math.log(max(float(outage), P_FLOOR))


class StartCentredReward(gym.Wrapper):
    """Learns on ``r - r(start)``; ``info["paper_reward"]`` keeps the paper's reward."""

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self._baseline = reward_at(info["outage"])
        return obs, info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        info["paper_reward"] = float(reward)
        return obs, float(reward) - self._baseline, terminated, truncated, info
