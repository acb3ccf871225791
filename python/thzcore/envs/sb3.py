"""The batched full variant as a stable-baselines3 ``VecEnv`` (imports SB3; not loaded by
``thzcore.envs`` itself)."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices

from .full import UavThzEnv
from .vector import UavThzVectorEnv


class UavThzSb3VecEnv(VecEnv):
    """SB3 view of :class:`UavThzVectorEnv`: N full-variant copies, one core call per step.

    Same arguments as :class:`UavThzVectorEnv` (``num_envs``, ``outage_seed``, the
    :class:`UavThzEnv` keyword arguments). SB3 conventions: a copy whose episode ends is
    reset in the same step; its ``infos[i]`` is the ended step's info with
    ``"terminal_observation"`` and ``"TimeLimit.truncated"`` (True: every end is a
    truncation), and ``reset_infos[i]`` the new episode's first info. Seeds set by
    :meth:`seed` apply at the next :meth:`reset` (copy i gets ``seed + i``).
    """

    def __init__(self, num_envs: int, outage_seed: int | None = None, **env_kwargs: Any) -> None:
        self.vector = UavThzVectorEnv(num_envs, outage_seed=outage_seed, **env_kwargs)
        super().__init__(self.vector.num_envs, self.vector.single_observation_space, self.vector.single_action_space)
        self._actions: np.ndarray | None = None

    @property
    def envs(self) -> list[UavThzEnv]:
        return self.vector.envs

    def reset(self) -> np.ndarray:
        obs, infos = self.vector.reset_lists(list(self._seeds))
        self.reset_infos = infos
        self._reset_seeds()
        self._reset_options()
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions)

    def step_wait(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[dict[str, Any]]]:
        obs, rewards, terminated, truncated, infos, ended = self.vector.step_lists(self._actions)
        dones = terminated | truncated
        for i, info in enumerate(infos):
            info["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
        for i, (final_obs, _final_info, reset_info) in ended.items():
            infos[i]["terminal_observation"] = final_obs
            self.reset_infos[i] = reset_info
        return obs, rewards.astype(np.float32), dones, infos

    def close(self) -> None:
        self.vector.close()

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        return [getattr(self.envs[i], attr_name) for i in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        for i in self._get_indices(indices):
            setattr(self.envs[i], attr_name, value)

    def env_method(
        self, method_name: str, *method_args: Any, indices: VecEnvIndices = None, **method_kwargs: Any
    ) -> list[Any]:
        return [getattr(self.envs[i], method_name)(*method_args, **method_kwargs) for i in self._get_indices(indices)]

    def env_is_wrapped(
        self, wrapper_class: type[gym.Wrapper[Any, Any, Any, Any]], indices: VecEnvIndices = None
    ) -> list[bool]:
        return [False for _ in self._get_indices(indices)]  # the copies are bare envs
