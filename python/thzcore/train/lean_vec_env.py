"""SB3's ``DummyVecEnv`` without its deep copies, for envs that return fresh infos.

``DummyVecEnv.step_wait`` returns ``deepcopy(self.buf_infos)`` and a deep copy of its
observation buffer at every step. The copy of the infos guards against an env that
mutates an info dict (or an array in it) after returning it; the paper env builds a new
dict of new arrays at every step and reset, and no one keeps a reference into them, so the
copy (about 40 ``copy.deepcopy`` calls a step, most of them on small arrays) changes
nothing but the time. :class:`CopyFreeVecEnv` hands on the list of the step's info dicts
(a new list, the same dicts) and copies the observation buffer with ``np.copy``, so the
values every caller sees are the same.
"""

from __future__ import annotations

import numpy as np
from stable_baselines3.common.vec_env import DummyVecEnv
from stable_baselines3.common.vec_env.base_vec_env import VecEnvObs, VecEnvStepReturn


class CopyFreeVecEnv(DummyVecEnv):
    """``DummyVecEnv`` whose step hands on the envs' own info dicts instead of deep copies;
    for envs that never mutate an info after returning it (the module docs)."""

    def step_wait(self) -> VecEnvStepReturn:
        # DummyVecEnv.step_wait, but the infos are not deep-copied
        for env_idx in range(self.num_envs):
            obs, self.buf_rews[env_idx], terminated, truncated, self.buf_infos[env_idx] = self.envs[env_idx].step(
                self.actions[env_idx]
            )
            self.buf_dones[env_idx] = terminated or truncated
            self.buf_infos[env_idx]["TimeLimit.truncated"] = truncated and not terminated
            if self.buf_dones[env_idx]:
                self.buf_infos[env_idx]["terminal_observation"] = obs
                obs, self.reset_infos[env_idx] = self.envs[env_idx].reset()
            self._save_obs(env_idx, obs)
        return (self._obs_from_buf(), np.copy(self.buf_rews), np.copy(self.buf_dones), list(self.buf_infos))

    def _obs_from_buf(self) -> VecEnvObs:
        if self.keys == [None]:  # a Box (not a Dict) observation: one array buffer
            return np.copy(self.buf_obs[None])  # type: ignore[index]
        return super()._obs_from_buf()
