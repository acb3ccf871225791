"""SB3's off-policy ``learn`` loop for Algorithm 1, with the env step run beside the
gradient step when neither can see the other.

With ``train_freq = 1`` and one env, SB3 alternates one env step (``collect_rollouts``)
and one gradient step (``train``). On the paper env the step is mostly the core's outage
call, which releases the GIL, and the gradient step is torch on one thread, so the two
could share the machine's cores. In SB3's order the gradient step of step ``t`` comes
after the env step ``t``, its callbacks and the storing of its transition, and it reads
the transition only if the mini-batch draws its row. :func:`learn` runs SB3's loop and,
for a step where nothing the gradient step reads depends on the env step, starts the env
step on a worker thread and runs the gradient step meanwhile:

* the mini-batch's rows are drawn before the env step (``np.random.randint`` with SB3's
  bounds after the add; nothing draws from numpy's global generator in between, since the
  paper env, its wrappers and the callbacks below draw nothing) and the step overlaps only
  if they miss the row the transition will be stored in;
* the step is not the last of an episode (``UavThzPaperEnv.ends_after_next_step``): at an
  episode end the callbacks record the episode, may save the model, and SB3 writes the
  logs, all before the gradient step, so such steps run in SB3's order;
* every callback's own class says ``overlap_safe = True`` (:func:`overlap_safe`; a
  subclass does not inherit the flag): it acts only at an episode end, never stops the
  training and has no rollout hooks, so it cannot see that the gradient step came first;
* the env is a one-env ``DummyVecEnv`` of ``Monitor`` and ``ShiftedReward`` around a
  ``UavThzPaperEnv`` (what ``make_td3`` builds), which shares nothing with the networks.

Everything else is SB3's code in SB3's order (``_sample_action``, ``_store_transition``,
the logs, the callbacks), so the replay buffer, the weights, the random generators and
the logged values are the same (``tests/test_lean_collect.py`` against ``TD3.learn``).
Anything outside these conditions runs SB3's ``learn`` unchanged.
"""

from __future__ import annotations

import dataclasses
import time
from concurrent.futures import Future, ThreadPoolExecutor, wait
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.callbacks import BaseCallback, CallbackList, ConvertCallback
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.type_aliases import TrainFreq, TrainFrequencyUnit
from stable_baselines3.common.vec_env import DummyVecEnv

from ..envs.paper import UavThzPaperEnv
from .reward import ShiftedReward

_WRAPPERS = (Monitor, ShiftedReward)


@dataclasses.dataclass
class OverlapStats:
    """What :func:`learn` did: env steps run beside a gradient step, the others, and the
    wall time the loop waited for an overlapped env step after its gradient step."""

    overlapped: int = 0
    sequential: int = 0
    waited_s: float = 0.0


def paper_env_of(env: Any) -> UavThzPaperEnv | None:
    """The paper env of a one-env ``DummyVecEnv`` of Monitor / ShiftedReward wrappers, else None."""
    if not isinstance(env, DummyVecEnv) or env.num_envs != 1:
        return None
    inner: gym.Env[Any, Any] = env.envs[0]
    while type(inner) in _WRAPPERS:
        inner = inner.env  # type: ignore[attr-defined]
    return inner if type(inner) is UavThzPaperEnv else None


def callbacks_safe(callback: Any, progress_bar: bool = False) -> bool:
    """Whether ``callback`` (what ``learn`` takes: None, one callback, a list, or a
    CallbackList) holds only :data:`OVERLAP_SAFE` ones, and no SB3 progress bar is asked for."""
    if progress_bar:
        return False
    if callback is None or (type(callback) is ConvertCallback and callback.callback is None):
        return True  # SB3 wraps None in a ConvertCallback that does nothing
    if type(callback) is CallbackList:
        return callbacks_safe(callback.callbacks)
    if isinstance(callback, list):
        return all(callbacks_safe(c) for c in callback)
    return overlap_safe(callback)


def overlap_safe(callback: Any) -> bool:
    """Whether the callback's own class (not a base class) declares ``overlap_safe = True``:
    its ``_on_step`` acts only at an episode end and returns True, and it has no rollout
    hooks (thzcore's :class:`~.callbacks.EpisodeRecorder`, ``EpisodeCheckpoint`` and
    ``EpisodeProgress``)."""
    return isinstance(callback, BaseCallback) and type(callback).__dict__.get("overlap_safe") is True


def applies(model: OffPolicyAlgorithm) -> bool:
    """Whether the model's settings are the ones :func:`learn` overlaps for (the module docs)."""
    buf = model.replay_buffer
    return (
        paper_env_of(model.env) is not None
        and model._vec_normalize_env is None
        and _one_step(model.train_freq)
        and model.gradient_steps == 1
        and not model.use_sde
        and type(buf) is ReplayBuffer
        and not buf.optimize_memory_usage
        and buf.n_envs == 1
        and model.device.type == "cpu"
    )


def _one_step(train_freq: object) -> bool:
    """Whether SB3's ``train_freq`` (a TrainFreq after setup) is one env step."""
    return isinstance(train_freq, TrainFreq) and tuple(train_freq) == (1, TrainFrequencyUnit.STEP)


def learn(model: Any, total_timesteps: int, callback: BaseCallback, log_interval: int | None) -> OverlapStats:
    """SB3's ``OffPolicyAlgorithm.learn`` after ``_setup_learn`` and ``on_training_start``, for
    a model :func:`applies` to and safe callbacks: one-step rollouts and a gradient step
    after each once learning has started, overlapped where the module docs allow.
    ``model`` draws its mini-batch from ``model.take_rows(rows)`` when rows were drawn ahead."""
    env = model.env
    paper = paper_env_of(env)
    assert paper is not None and callbacks_safe(callback)
    buf: ReplayBuffer = model.replay_buffer
    noise = model.action_noise
    stats = OverlapStats()
    with ThreadPoolExecutor(1, thread_name_prefix="thzcore-env-step") as pool:
        while model.num_timesteps < total_timesteps:
            # collect_rollouts with train_freq = 1 step
            model.policy.set_training_mode(False)
            callback.on_rollout_start()
            actions, buffer_actions = model._sample_action(model.learning_starts, noise, 1)
            trained = False
            if model.num_timesteps + 1 > model.learning_starts and not paper.ends_after_next_step():
                # the rows train() would draw after the add, drawn now (the same draw)
                upper = buf.buffer_size if buf.full else buf.pos + 1
                rows = np.random.randint(0, upper, size=model.batch_size)
                model.draw_ahead(rows)
                if not (rows == buf.pos).any():
                    future = pool.submit(env.step, actions)
                    new_obs, rewards, dones, infos = _beside(future, model, stats)
                    if dones[0]:
                        raise RuntimeError("the paper env ended an episode it said would go on")
                    trained = True
                    stats.overlapped += 1
            if not trained:
                new_obs, rewards, dones, infos = env.step(actions)
                model.num_timesteps += 1
                stats.sequential += 1
            callback.update_locals(locals())
            if not callback.on_step():  # safe callbacks never stop: kept for SB3's contract
                break
            model._update_info_buffer(infos, dones)
            model._store_transition(buf, buffer_actions, new_obs, rewards, dones, infos)
            model._update_current_progress_remaining(model.num_timesteps, model._total_timesteps)
            model._on_step()
            if dones[0]:
                model._episode_num += 1
                if noise is not None:
                    noise.reset()
                if log_interval is not None and model._episode_num % log_interval == 0:
                    model.dump_logs()
            callback.on_rollout_end()
            # learn's gradient step after the rollout
            if not trained and model.num_timesteps > 0 and model.num_timesteps > model.learning_starts:
                model.train(batch_size=model.batch_size, gradient_steps=model.gradient_steps)
    return stats


def _beside(future: Future[Any], model: Any, stats: OverlapStats) -> Any:
    """The gradient step of this env step while the env steps on the worker, then the env's
    result. The counters train() sees are the ones SB3 has set by then (the step counted,
    the progress updated); the worker is always waited for, also when train() raises."""
    try:
        model.num_timesteps += 1
        model._update_current_progress_remaining(model.num_timesteps, model._total_timesteps)
        model.train(batch_size=model.batch_size, gradient_steps=1)
    finally:
        start = time.perf_counter()
        wait([future])
        stats.waited_s += time.perf_counter() - start
    return future.result()
