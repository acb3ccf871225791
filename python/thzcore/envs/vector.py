"""N copies of the full variant whose outage estimates go to the core in one call."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from .._checks import check_int
from ..batched_motion import core_moves, move_many
from ._common import MAX_SEED, check_actions, check_seed
from .full import UavThzEnv
from .outcomes import Outcomes, State

StepLists = tuple[
    np.ndarray,
    np.ndarray,
    np.ndarray,
    np.ndarray,
    list[dict[str, Any]],
    dict[int, tuple[np.ndarray, dict[str, Any], dict[str, Any]]],
]
"""``obs``, ``rewards``, ``terminated``, ``truncated``, per-copy infos and the copies that ended."""


class UavThzVectorEnv(VectorEnv):
    """``num_envs`` independent :class:`UavThzEnv` copies stepped together.

    A ``gymnasium.vector.VectorEnv`` so that any Gymnasium learner can use it;
    :class:`thzcore.envs.sb3.UavThzSb3VecEnv` is the same batching as an SB3 ``VecEnv``.
    Each :meth:`step` moves every copy (in one core call for the acceleration and velocity
    actions), then evaluates the outage of all copies, and of the first state of every copy
    that autoresets in this step, with their observations, in ONE core call (parallel in
    Rust, GIL released; :func:`thzcore.envs.outcomes.evaluate_states`).

    Autoreset: ``AutoresetMode.SAME_STEP``: a copy whose episode ends returns the first
    observation of its next episode; the last observation and info of the ended episode
    are in ``info["final_obs"]`` / ``info["final_info"]`` (masked by ``info["_final_obs"]``).

    Outage seed: ``outage_jobs`` takes one seed for all jobs, so every copy uses the same
    fixed outage seed (common random numbers across copies and episodes): ``outage_seed``
    if given, else one drawn at the first seeded reset from the first copy's seed (or from
    OS entropy when reset without a seed) and kept. Copy ``i`` then follows exactly the
    trajectory of ``UavThzEnv(outage_seed=vec.outage_seed, **env_kwargs)`` reset with the
    same seed and fed the same actions.

    Arguments: ``num_envs`` in [1, 4096]; ``outage_seed`` None or an int in [0, 2^63 - 1];
    ``env_kwargs``: the :class:`UavThzEnv` arguments (``render_mode`` is not supported
    here).
    """

    metadata = {"autoreset_mode": AutoresetMode.SAME_STEP, "render_modes": []}

    def __init__(self, num_envs: int, outage_seed: int | None = None, **env_kwargs: Any):
        self.num_envs = check_int("num_envs", num_envs, 1, 4096)
        self.fixed_outage_seed = check_seed("outage_seed", outage_seed)
        if env_kwargs.get("render_mode") is not None:
            raise ValueError("render_mode is out of range for the vector env: allowed None")
        if "outage_seed" in env_kwargs:
            raise TypeError("pass outage_seed to UavThzVectorEnv itself, not in env_kwargs")
        self.envs = [UavThzEnv(**env_kwargs) for _ in range(self.num_envs)]
        first = self.envs[0]
        self.scenario = first.scenario
        self.single_observation_space = first.observation_space
        self.single_action_space = first.action_space
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.render_mode = None
        self._outage_seed: int | None = self.fixed_outage_seed
        self._set_outage_seed()

    @property
    def outage_seed(self) -> int | None:
        """The outage seed every copy uses (None before the first reset when not given)."""
        return self._outage_seed

    def _set_outage_seed(self) -> None:
        for env in self.envs:
            env.fixed_outage_seed = self._outage_seed

    def _evaluate(self, states: list[State], owners: Sequence[int] | None = None) -> Outcomes:
        """The outage of every state; ``owners[k]`` is the copy state k belongs to (default k):
        its allocation warm start, with ``allocate`` (the copies then go one by one, each
        allocation parallel in the core)."""
        first = self.envs[0]
        if self._outage_seed is None:
            raise RuntimeError("call reset() before step()")
        if first.allocate is not None:
            who = list(range(len(states))) if owners is None else list(owners)
            return first.outcomes(states, owners=[self.envs[o] for o in who])
        return first.outcomes(states)

    def reset(
        self, *, seed: None | int | Sequence[int | None] = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        if seed is None or isinstance(seed, (int, np.integer)):
            seeds = [None if seed is None else int(seed) + i for i in range(self.num_envs)]
        else:
            seeds = list(seed)
        obs, info_list = self.reset_lists(seeds)
        return obs, self.batch_infos({}, info_list)

    def step(self, actions: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        obs, rewards, terminated, truncated, step_infos, ended = self.step_lists(actions)
        infos: dict[str, Any] = {}
        for i, (final_obs, final_info, reset_info) in ended.items():
            infos = self._add_info(infos, {"final_obs": final_obs, "final_info": final_info}, i)
            step_infos[i] = reset_info
        return obs, rewards, terminated, truncated, self.batch_infos(infos, step_infos)

    def batch_infos(self, infos: dict[str, Any], copies: list[dict[str, Any]]) -> dict[str, Any]:
        """``infos`` updated with ``self._add_info(infos, copies[i], i)`` for every copy
        (gymnasium's batching of per-copy info dicts); when every copy's dict has the same keys,
        values of the same types and arrays of the same shapes, and ``infos`` holds none of
        those keys, the same dict is built one key at a time: one array per key from the
        column of values (the dtype gymnasium picks from the first value), and masks all True."""
        first = copies[0]
        keys = list(first)
        uniform = not any(key in infos for key in keys) and all(list(info) == keys for info in copies)
        columns: list[tuple[str, np.ndarray]] = []
        for key in keys if uniform else ():
            value = first[key]
            kind = type(value)
            column = [info[key] for info in copies]
            if len(set(map(type, column))) != 1:  # (the first value's type is kind)
                uniform = False
                break
            if kind in (int, float, bool) or issubclass(kind, np.number):
                columns.append((key, np.array(column, dtype=kind)))
            elif kind is np.ndarray and {(v.shape, v.dtype) for v in column} == {(value.shape, value.dtype)}:
                # arrays of one shape and dtype: np.array stacks them as np.stack does, at less
                # cost (object arrays go through np.stack, which never looks inside their items)
                columns.append((key, np.stack(column) if value.dtype == object else np.array(column)))
            else:  # nested dicts, objects, ragged arrays: gymnasium's own way
                uniform = False
                break
        if not uniform:
            for i, info in enumerate(copies):
                infos = self._add_info(infos, info, i)
            return infos
        every = np.ones(self.num_envs, dtype=np.bool_)
        for key, array in columns:
            infos[key], infos[f"_{key}"] = array, every.copy()
        return infos

    def step_lists(self, actions: Any) -> StepLists:
        """One step of every copy with per-copy info dicts (the form SB3 wants).

        Returns ``obs`` (N, obs_size) float32 (a copy whose episode ended holds its next
        episode's first observation), ``rewards`` (N,), ``terminated``, ``truncated`` (N,)
        bool, ``step_infos`` (N dicts, the info of this step) and ``ended``: for each copy
        that ended, ``{i: (final_obs, final_info, reset_info)}``.
        """
        checked = check_actions(actions, self.num_envs)  # a bad action is refused before any copy moves
        envs, n = self.envs, self.num_envs
        if self._outage_seed is None:
            raise RuntimeError("call reset() before step()")
        mode = envs[0].action_mode
        if core_moves(mode):
            for env in envs:
                env._process()  # raises before anything moves if a copy was never reset
            pos, vel, acc, peak, stopped, braked = move_many(
                self.scenario, mode, np.array([env._pos for env in envs]), np.array([env._vel for env in envs]), checked
            )
            peaks = peak.tolist()
            for i, env in enumerate(envs):
                env.advance(pos[i], vel[i], None, (stopped[i], acc[i], peaks[i], braked[i], pos[i : i + 1].copy()))
        else:
            for env, a in zip(envs, checked, strict=True):
                env.prepare_step(a, checked=True)
        states = [env.outage_state() for env in envs]
        # With allocate, each copy's step is evaluated before any autoreset touches the copy
        # (its warm start belongs to the episode that ends), as a lone env would do it.
        early = self._evaluate(states) if envs[0].allocate is not None else None
        ending: list[tuple[int, dict[str, Any], dict[str, Any]]] = []
        for i, env in enumerate(envs):
            # truncation depends only on the topology change count, known before the outage
            if env.truncation_due:
                final_state = env.snapshot()
                env.begin_episode(None)
                states.append(env.outage_state())
                ending.append((i, final_state, env.snapshot()))
        if early is None:
            out = self._evaluate(states)
            fresh_out, offset = out, n
        else:
            out, offset = early, 0
            fresh_out = self._evaluate(states[n:], owners=[i for i, _, _ in ending]) if ending else early
        for i, final_state, _ in ending:
            envs[i].restore(final_state)
        rewards = np.empty(n)
        truncated = np.zeros(n, dtype=bool)
        step_infos: list[Any] = [None] * n
        for i, env in enumerate(envs):
            _, rewards[i], _, truncated[i], step_infos[i] = env.finish_step(out, i)
        obs = out.obs[:n]
        ended: dict[int, tuple[np.ndarray, dict[str, Any], dict[str, Any]]] = {}
        for k, (i, _, fresh_state) in enumerate(ending):
            env = envs[i]
            final_obs = obs[i].copy()
            env.restore(fresh_state)
            obs[i], reset_info = env.finish_reset(fresh_out, offset + k)
            ended[i] = (final_obs, step_infos[i], reset_info)
        return obs, rewards, np.zeros(n, dtype=bool), truncated, step_infos, ended

    def reset_lists(self, seeds: Sequence[int | None]) -> tuple[np.ndarray, list[dict[str, Any]]]:
        """Reset with one seed per copy; returns ``obs`` (N, obs_size) and N info dicts."""
        if len(seeds) != self.num_envs:
            raise ValueError(f"seed must be None, an int or a sequence of {self.num_envs} seeds, got {len(seeds)}")
        if self.fixed_outage_seed is None and (self._outage_seed is None or seeds[0] is not None):
            self._outage_seed = int(np.random.default_rng(seeds[0]).integers(0, MAX_SEED))
            self._set_outage_seed()
        for env, s in zip(self.envs, seeds, strict=True):
            env.begin_episode(s)
        out = self._evaluate([env.outage_state() for env in self.envs])
        infos = [env.finish_reset(out, i)[1] for i, env in enumerate(self.envs)]
        return out.obs, infos

    def close_extras(self, **kwargs: Any) -> None:
        for env in self.envs:
            env.close()
