"""LeanTD3's learn loop (env steps beside gradient steps, thzcore.train.lean_collect) gives
what SB3's ``TD3.learn`` gives on the same seeds: the same replay buffer, weights, targets,
Adam moments, random generator states, episode records and logged values, bit for bit."""

import csv

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

import torch
from stable_baselines3 import TD3
from stable_baselines3.common.callbacks import BaseCallback, ConvertCallback
from stable_baselines3.common.logger import configure
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.noise import NormalActionNoise
from stable_baselines3.common.vec_env import DummyVecEnv

import thzcore
from thzcore.train import TD3Config
from thzcore.train.algorithm1 import make_paper_env
from thzcore.train.callbacks import EpisodeCheckpoint, EpisodeProgress, EpisodeRecorder
from thzcore.train.flat_adam import FlatAdam
from thzcore.train.lean_collect import callbacks_safe
from thzcore.train.lean_td3 import LeanTD3, normal_noise
from thzcore.train.lean_vec_env import CopyFreeVecEnv
from thzcore.train.policy import PaperTD3Policy
from thzcore.train.reward import ShiftedReward

SC = thzcore.Scenario()
SBS = thzcore.random_topology(SC, 3, 0)
# a buffer smaller than the run, so that the rows of the full buffer are drawn too
CFG = TD3Config(learning_starts=20, batch_size=8, buffer_size=48)
STEPS = 150  # 15 episodes of 10 steps


class _Counting(BaseCallback):
    """A callback that is not marked overlap-safe (it could look at the model at any step)."""

    def _on_step(self) -> bool:
        return True


def _run(cls, method, tmp_path, extra_callback=None):
    """A model of ``cls`` built as ``make_td3`` builds it (SB3's own ``DummyVecEnv`` for
    SB3's TD3), trained for STEPS steps with thzcore's episode callbacks and a CSV logger;
    returns the model, its history and everything compared."""
    cfg = CFG.replace(outage_method=method, outage_samples=64)
    env = make_paper_env(SC, SBS, np.array([60.0, 70.0, 80.0]), cfg, 1)
    single = ShiftedReward(env)
    vec = (CopyFreeVecEnv if cls is LeanTD3 else DummyVecEnv)([lambda: Monitor(single)])
    torch.set_num_threads(1)
    model = cls(
        PaperTD3Policy,
        vec,
        # a schedule, so that the progress the gradient steps see is compared too
        learning_rate=lambda progress: cfg.learning_rate * progress,
        buffer_size=cfg.buffer_size,
        learning_starts=cfg.learning_starts,
        batch_size=cfg.batch_size,
        tau=cfg.tau,
        gamma=cfg.gamma,
        train_freq=1,
        gradient_steps=1,
        action_noise=NormalActionNoise(np.zeros(3), cfg.exploration_noise * np.ones(3)),
        policy_delay=cfg.policy_delay,
        target_policy_noise=cfg.target_policy_noise,
        target_noise_clip=cfg.target_noise_clip,
        policy_kwargs={"net_arch": list(cfg.net_arch), "optimizer_class": FlatAdam},
        seed=0,
        verbose=0,
    )
    log_dir = tmp_path / cls.__name__
    model.set_logger(configure(str(log_dir), ["csv"]))
    history = []
    saves = []
    callbacks = [
        EpisodeRecorder(None, history),
        EpisodeCheckpoint(3, history, lambda: saves.append(model.actor.mu[0].weight.detach().clone())),
        EpisodeProgress(STEPS // 10, history, disable=True),
    ]
    if extra_callback is not None:
        callbacks.append(extra_callback)
    model.learn(total_timesteps=STEPS, callback=callbacks)
    buf = model.replay_buffer
    state = {f"policy.{k}": v.clone() for k, v in model.policy.state_dict().items()}
    for name in ("actor", "critic"):
        for k, entry in getattr(model, name).optimizer.state_dict()["state"].items():
            state[f"{name}.adam.{k}.exp_avg"] = entry["exp_avg"].clone()
            state[f"{name}.adam.{k}.exp_avg_sq"] = entry["exp_avg_sq"].clone()
    arrays = {
        n: getattr(buf, n).copy()
        for n in ("observations", "next_observations", "actions", "rewards", "dones", "timeouts")
    }
    model.logger.close()
    with open(log_dir / "progress.csv") as fh:
        logged = [{k: v for k, v in row.items() if not k.startswith("time/")} for row in csv.DictReader(fh)]
    numpy_state = np.random.get_state()
    return model, {
        "state": state,
        "buffer": arrays,
        "position": (buf.pos, buf.full),
        "counters": (model.num_timesteps, model._n_updates, model._episode_num),
        "history": history,
        "saves": saves,
        "logged": logged,
        "numpy": (numpy_state[1].copy(), numpy_state[2:]),
        "torch": torch.get_rng_state().clone(),
        "action_space": model.action_space.np_random.bit_generator.state,
    }


def _assert_same(got, want):
    assert got["state"].keys() == want["state"].keys() and len(got["state"]) > 40
    for k in want["state"]:
        assert torch.equal(got["state"][k], want["state"][k]), k
    for k in want["buffer"]:
        assert np.array_equal(got["buffer"][k], want["buffer"][k]), k
    assert got["position"] == want["position"]
    assert got["counters"] == want["counters"]
    assert got["history"] == want["history"]
    assert len(got["saves"]) == len(want["saves"]) > 0
    assert all(torch.equal(a, b) for a, b in zip(got["saves"], want["saves"], strict=True))
    assert got["logged"] == want["logged"] and len(want["logged"]) >= 3
    assert np.array_equal(got["numpy"][0], want["numpy"][0]) and got["numpy"][1] == want["numpy"][1]
    assert torch.equal(got["torch"], want["torch"])
    assert got["action_space"] == want["action_space"]


@pytest.mark.parametrize("method", ["mc", "quadrature"])
def test_overlapped_learning_is_sb3s_bit_for_bit(method, tmp_path):
    lean_model, lean = _run(LeanTD3, method, tmp_path)
    sb3_model, sb3 = _run(TD3, method, tmp_path)
    stats = lean_model.overlap_stats
    # the overlap ran, and so did the steps it must not overlap (episode ends, new rows)
    assert stats is not None and stats.overlapped > 60 and stats.sequential > 20
    assert stats.overlapped + stats.sequential == STEPS
    assert lean["position"] == (STEPS % CFG.buffer_size, True)  # the buffer wrapped around
    _assert_same(lean, sb3)


def test_a_callback_not_marked_safe_runs_sb3s_loop(tmp_path):
    model, lean = _run(LeanTD3, "mc", tmp_path, extra_callback=_Counting())
    assert model.overlap_stats is None  # SB3's own learn
    _, sb3 = _run(TD3, "mc", tmp_path, extra_callback=_Counting())
    _assert_same(lean, sb3)


def test_only_callbacks_marked_on_their_own_class_are_safe():
    class Sub(EpisodeRecorder):
        pass

    history = []
    assert callbacks_safe([EpisodeRecorder(None, history), EpisodeProgress(3, history, disable=True)])
    assert callbacks_safe(None) and not callbacks_safe(None, progress_bar=True)
    assert callbacks_safe(ConvertCallback(None)) and not callbacks_safe(ConvertCallback(lambda a, b: True))
    assert not callbacks_safe(lambda a, b: True)  # a functional callback may look at anything
    assert not callbacks_safe([EpisodeRecorder(None, history), _Counting()])
    assert not callbacks_safe(Sub(None, history))  # a subclass may act at any step


def test_normal_noise_draws_numpys_normal():
    for mu, sigma in [(np.zeros(3), 0.1 * np.ones(3)), (np.array([0.3, -1.7, 2.2]), np.array([0.01, 0.5, 3.0]))]:
        noise = NormalActionNoise(mu, sigma)
        np.random.seed(3)
        want = [noise() for _ in range(7)]  # 21 draws: an odd count leaves a cached Gaussian
        after = np.random.get_state()
        np.random.seed(3)
        got = [normal_noise(noise) for _ in range(7)]
        assert all(a.dtype == b.dtype and np.array_equal(a, b) for a, b in zip(got, want, strict=True))
        state = np.random.get_state()
        assert np.array_equal(state[1], after[1]) and state[2:] == after[2:]


def test_the_paper_env_says_which_step_ends_the_episode():
    env = make_paper_env(
        SC, SBS, np.array([60.0, 70.0, 80.0]), CFG.replace(episode_steps=4, outage_method="mc", outage_samples=16), 1
    )
    for _ in range(2):
        env.reset()
        for _ in range(4):
            ends = env.ends_after_next_step()
            _, _, terminated, truncated, _ = env.step(np.zeros(3, dtype=np.float32))
            assert ends == (terminated or truncated)
