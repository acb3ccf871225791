"""The full variant's step as the envs computed it before the batched core calls: the motion
by ``thzcore.actuation.actuate`` (Python), one ``thzcore.outage`` (or ``outage_jobs``) result
object per copy, the observation by ``thzcore.observation.full_observation`` and the info
by ``_slot_info``. The second implementation the envs must match bit for bit
(``tests/test_env_outcomes.py``), and the baseline of ``benches/bench_env.py``.

Only the episode bookkeeping (``begin_episode``, ``advance``: clock, topology changes,
snapshots) is the env's own."""

from __future__ import annotations

from typing import Any

import numpy as np

from thzcore.actuation import actuate
from thzcore.envs import UavThzEnv, UavThzVectorEnv
from thzcore.envs._common import MAX_SEED, check_action, check_actions
from thzcore.envs.full import job_of
from thzcore.observation import full_observation
from thzcore.outage import OutageResult, outage, outage_jobs, reward_of


class ReferenceEnv(UavThzEnv):
    """:class:`UavThzEnv` stepped the previous way (no allocation)."""

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        self.begin_episode(seed)
        return self.reference_finish_reset(self.reference_outage())

    def step(self, action: Any):
        self.reference_prepare(check_action(action, (3,)))
        return self.reference_finish_step(self.reference_outage())

    def reference_prepare(self, a: np.ndarray) -> None:
        self._process()
        move = actuate(self.scenario, self.action_mode, self._pos, self._vel, a)
        self.advance(
            move.position,
            move.velocity,
            move.target,
            (move.stopped, move.acceleration, move.max_accel, move.braked, move.path),
        )

    def reference_job(self):
        return job_of(self.outage_state())

    def reference_outage(self) -> OutageResult:
        position, sbs, slots = self.reference_job()
        return outage(
            self.scenario,
            position,
            sbs,
            samples=self.outage_samples,
            seed=self._outage_seed,
            geometry=self.geometry,
            antennas=slots,
            **self.outage_options,
        )

    def reference_finish_reset(self, result: OutageResult):
        self._ref_result = result
        return self.reference_observation(), self.reference_info()

    def reference_finish_step(self, result: OutageResult):
        self._ref_result = result
        info = self.reference_info()
        changed, (stopped, acceleration, max_accel, braked, path) = self._pending
        info.update(
            changed=changed, stopped=stopped, acceleration=acceleration, max_accel=max_accel, braked=braked, path=path
        )
        return self.reference_observation(), reward_of(info["outage"]), False, self.truncation_due, info

    def reference_observation(self) -> np.ndarray:
        topo = self._process()
        target = self._target if self.action_mode == "waypoint" else None
        return full_observation(
            self.scenario, self._pos, self._vel, topo.positions, topo.active, self._ref_result.per_link, target
        )

    def reference_info(self) -> dict[str, Any]:
        topo = self._process()
        slots, sbs, layout = self._layout()
        info = self._slot_info(self._ref_result, slots, sbs, layout)
        info.update(
            position=self._pos.copy(),
            velocity=self._vel.copy(),
            target=self._target.copy(),
            time_s=self._t,
            next_change_s=topo.next_change_s,
            time_to_change_s=topo.next_change_s - self._t,
            topology_changes=self._n_changes,
        )
        return info

    @property
    def last_result(self) -> OutageResult:
        return self._ref_result


class ReferenceVectorEnv(UavThzVectorEnv):
    """:class:`UavThzVectorEnv` over :class:`ReferenceEnv` copies, stepped the previous way:
    every copy moved in Python, one ``outage_jobs`` call for all of them (and the first
    states of the copies that autoreset), then one observation and info per copy, and
    gymnasium's ``step`` batching those infos as before. No allocation."""

    def __init__(self, num_envs: int, outage_seed: int | None = None, **env_kwargs: Any):
        super().__init__(num_envs, outage_seed=outage_seed, **env_kwargs)
        self.envs = [ReferenceEnv(**env_kwargs) for _ in range(self.num_envs)]
        self._set_outage_seed()

    def _reference_outage(self, jobs: list) -> list[OutageResult]:
        first = self.envs[0]
        return outage_jobs(
            self.scenario,
            jobs,
            samples=first.outage_samples,
            seed=self._outage_seed,
            geometry=first.geometry,
            **first.outage_options,
        )

    def step_lists(self, actions: Any):
        checked = check_actions(actions, self.num_envs)
        n = self.num_envs
        jobs = []
        for env, a in zip(self.envs, checked, strict=True):
            env.reference_prepare(a)
            jobs.append(env.reference_job())
        ending = []
        for i, env in enumerate(self.envs):
            if env.truncation_due:
                final_state = env.snapshot() | {"_ref_result": getattr(env, "_ref_result", None)}
                env.begin_episode(None)
                jobs.append(env.reference_job())
                ending.append((i, final_state, env.snapshot()))
        results = self._reference_outage(jobs)
        obs = np.empty((n, self.envs[0].obs_size), dtype=np.float32)
        rewards = np.empty(n)
        terminated = np.zeros(n, dtype=bool)
        truncated = np.zeros(n, dtype=bool)
        infos: list[Any] = [None] * n
        for i, final_state, _ in ending:
            self.envs[i].restore(final_state)
        for i, env in enumerate(self.envs):
            obs[i], rewards[i], terminated[i], truncated[i], infos[i] = env.reference_finish_step(results[i])
        ended = {}
        for k, (i, _, fresh_state) in enumerate(ending):
            env = self.envs[i]
            final_obs = obs[i].copy()
            env.restore(fresh_state)
            obs[i], reset_info = env.reference_finish_reset(results[n + k])
            ended[i] = (final_obs, infos[i], reset_info)
        return obs, rewards, terminated, truncated, infos, ended

    def batch_infos(self, infos: dict[str, Any], copies: list[dict[str, Any]]) -> dict[str, Any]:
        """The previous batching of the per-copy infos (gymnasium's ``step``)."""
        first = copies[0]
        keys = list(first)
        uniform = not any(key in infos for key in keys) and all(list(info) == keys for info in copies)
        columns: list[tuple[str, np.ndarray]] = []
        for key in keys if uniform else ():
            value = first[key]
            kind = type(value)
            column = [info[key] for info in copies]
            if kind in (int, float, bool) or issubclass(kind, np.number):
                if not all(type(v) is kind for v in column):
                    uniform = False
                    break
                columns.append((key, np.array(column, dtype=kind)))
            elif kind is np.ndarray and all(
                type(v) is np.ndarray and v.shape == value.shape and v.dtype == value.dtype for v in column
            ):
                columns.append((key, np.stack(column)))
            else:
                uniform = False
                break
        if not uniform:
            for i, info in enumerate(copies):
                infos = self._add_info(infos, info, i)
            return infos
        for key, array in columns:
            infos[key], infos[f"_{key}"] = array, np.ones(self.num_envs, dtype=np.bool_)
        return infos

    def reset_lists(self, seeds):
        if self.fixed_outage_seed is None and (self._outage_seed is None or seeds[0] is not None):
            self._outage_seed = int(np.random.default_rng(seeds[0]).integers(0, MAX_SEED))
            self._set_outage_seed()
        for env, s in zip(self.envs, seeds, strict=True):
            env.begin_episode(s)
        results = self._reference_outage([env.reference_job() for env in self.envs])
        pairs = [env.reference_finish_reset(res) for env, res in zip(self.envs, results, strict=True)]
        return np.stack([o for o, _ in pairs]), [info for _, info in pairs]
