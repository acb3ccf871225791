"""The reward the full variant's learner sees: the paper's reward shifted to 0 at the QoS
bound, plus (optionally) potential-based shaping on the commanded waypoint.

* **Shift.** ``r' = r + ln P_out,th = ln(P_out,th / P_out)``: a constant shift
  (policy-invariant: episodes are truncated, never terminated, so TD3 bootstraps
  through their ends, see :mod:`thzcore.train.reward`).
* **Shaping** (waypoint action only). The state of the waypoint variant includes the
  commanded waypoint ``w`` (the tracker flies toward it). With the potential
  ``Phi(s) = r'(w) / (1 - gamma)``, the value of hovering at ``w`` forever, the learner
  gets ``r' + gamma Phi(s') - Phi(s)`` (Ng, Harada and Russell 1999: the optimal policy is
  unchanged for any potential of the state). A new waypoint is then credited in the
  step it is chosen, instead of only through bootstrapping over the flight to it.
  ``Phi`` needs the outage at the new waypoint: one more batched core call per step.
  At a reset the waypoint is the start point (the UAV holds its position).

``infos[i]["paper_reward"]`` keeps the paper's reward for the logs.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvObs, VecEnvStepReturn, VecEnvWrapper

from ..outage import P_FLOOR, outage_jobs


def _shifted(p_out: np.ndarray, shift: float) -> np.ndarray:
    return np.asarray(-np.log(np.maximum(p_out, P_FLOOR)) + shift, dtype=np.float64)


class LearnerReward(VecEnvWrapper):
    """Shift (always) and waypoint-potential shaping (``gamma`` not None) of a
    :class:`thzcore.envs.sb3.UavThzSb3VecEnv`."""

    def __init__(self, venv: VecEnv, p_out_th: float, gamma: float | None = None):
        super().__init__(venv)
        self.shift = math.log(p_out_th)
        self.gamma = gamma
        self._phi = np.zeros(self.num_envs)

    def _potential_of_infos(self, infos: list[dict[str, Any]]) -> np.ndarray:
        """``Phi`` of each info's state: the outage at its waypoint under its topology."""
        base: Any = self.venv  # a UavThzSb3VecEnv: its copies and its one outage seed
        first = base.envs[0]
        jobs = []
        for info in infos:
            mask = info["active_mask"]
            jobs.append((info["target"], info["sbs_positions"][mask], np.flatnonzero(mask)))
        results = outage_jobs(
            first.scenario,
            jobs,
            samples=first.outage_samples,
            seed=base.vector.outage_seed,
            geometry=first.geometry,
            **first.outage_options,
        )
        assert self.gamma is not None
        return _shifted(np.array([r.max for r in results]), self.shift) / (1.0 - self.gamma)

    def reset(self) -> VecEnvObs:
        obs = self.venv.reset()
        if self.gamma is not None:
            # At a reset the waypoint is the start point, whose outage the reset info has.
            self._phi = _shifted(np.array([i["outage"] for i in self.venv.reset_infos]), self.shift) / (
                1.0 - self.gamma
            )
        return obs

    def step_wait(self) -> VecEnvStepReturn:
        obs, rewards, dones, infos = self.venv.step_wait()
        learner = rewards.astype(np.float64) + self.shift
        if self.gamma is not None:
            # Phi(s') of the state the step reached (the ended episode's last state on a done).
            phi_next = self._potential_of_infos(infos)
            learner += self.gamma * phi_next - self._phi
            self._phi = phi_next
            for i in (int(k) for k in np.flatnonzero(dones)):
                self._phi[i] = _shifted(np.array([self.venv.reset_infos[i]["outage"]]), self.shift)[0] / (
                    1.0 - self.gamma
                )
        for k, info in enumerate(infos):
            info["paper_reward"] = float(rewards[k])
        return obs, learner.astype(np.float32), dones, infos
