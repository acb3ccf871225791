"""What Algorithm 1's collection skips gives what it did before: the paper env's start-point
outage (computed once per start, seed and topology) against a direct ``thzcore.outage``
call, ``CopyFreeVecEnv`` against SB3's ``DummyVecEnv`` step by step, and ``LeanTD3.predict``
against SB3's ``BasePolicy.predict``."""

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv

import thzcore
from thzcore.envs import UavThzPaperEnv
from thzcore.train import TD3Config
from thzcore.train.algorithm1 import make_paper_env, make_td3
from thzcore.train.lean_vec_env import CopyFreeVecEnv
from thzcore.train.reward import ShiftedReward

SC = thzcore.Scenario()
SBS = thzcore.random_topology(SC, 3, 0)


def _direct(env, point, sbs):
    return thzcore.outage(SC, point, sbs, samples=env.outage_samples, seed=env.outage_seed, **env.outage_options)


@pytest.mark.parametrize("method", ["mc", "quadrature"])
def test_reset_outage_follows_start_topology_and_seed(method):
    env = UavThzPaperEnv(SC, sbs=SBS, start=(60.0, 70.0, 80.0), outage_samples=256, outage_method=method)
    for seed in (1, 1, 2):  # a fixed seed per reset, then a new one
        _, info = env.reset(seed=seed)
        assert info["outage"] == _direct(env, env.start, SBS).max
    env.set_start((100.0, 40.0, 60.0))
    _, info = env.reset(seed=2)
    assert info["outage"] == _direct(env, env.start, SBS).max
    other = thzcore.random_topology(SC, 4, 5)
    env.set_topology(other)
    _, info = env.reset(seed=2)
    assert info["outage"] == _direct(env, env.start, other).max
    # a fixed outage seed (Algorithm 1's): every episode starts from the same outage
    fixed = UavThzPaperEnv(SC, sbs=SBS, outage_seed=7, outage_samples=256, outage_method=method)
    first = [fixed.reset()[1]["outage"] for _ in range(3)]
    assert first == [_direct(fixed, fixed.start, SBS).max] * 3


def test_copy_free_vec_env_steps_as_dummy_vec_env():
    def make():
        env = UavThzPaperEnv(SC, sbs=SBS, episode_steps=3, outage_samples=128, outage_seed=3, outage_method="mc")
        return Monitor(ShiftedReward(env))

    lean, sb3 = CopyFreeVecEnv([make]), DummyVecEnv([make])
    assert np.array_equal(lean.reset(), sb3.reset())
    actions = np.random.default_rng(0).uniform(-1, 1, (7, 1, 3)).astype(np.float32)
    kept = []
    for a in actions:  # two episode ends, with their resets and terminal observations
        got, want = lean.step(a), sb3.step(a)
        kept.append((got, want))
    for got, want in kept:  # compared after every later step: nothing returned was overwritten
        obs, rewards, dones, infos = got
        obs_s, rewards_s, dones_s, infos_s = want
        assert np.array_equal(obs, obs_s) and np.array_equal(rewards, rewards_s) and np.array_equal(dones, dones_s)
        assert infos[0].keys() == infos_s[0].keys()
        for key, value in infos_s[0].items():
            if key == "episode":  # Monitor's wall-clock time differs
                assert infos[0][key]["r"] == value["r"] and infos[0][key]["l"] == value["l"]
            else:
                assert np.array_equal(infos[0][key], value), key


def test_lean_predict_is_sb3s():
    cfg = TD3Config(learning_starts=10, batch_size=8, buffer_size=64)
    env = make_paper_env(SC, SBS, np.array([60.0, 70.0, 80.0]), cfg.replace(outage_method="mc", outage_samples=64), 1)
    model = make_td3(ShiftedReward(env), cfg, 0)
    model.learn(total_timesteps=30)
    obs = np.random.default_rng(1).uniform(-1, 1, (5, 3)).astype(np.float32)
    for batch in (obs, obs[:1], obs[0]):
        got, _ = model.predict(batch, deterministic=True)
        want, _ = BaseAlgorithm.predict(model, batch, deterministic=True)
        assert got.shape == want.shape and got.dtype == want.dtype
        assert np.array_equal(got, want)
    assert model._written_out() is not None  # the written-out forward pass answered


def test_paper_step_on_plain_floats_is_the_array_formulas():
    """The paper env's step and observation on plain floats against the array formulas
    they replace (the displacement scaled by ``np.linalg.norm``, ``displacement_step``,
    ``normalised_position`` clipped and cast), bit for bit, at the faces too."""
    from thzcore.envs import displacement_step
    from thzcore.observation import normalised_position

    env = UavThzPaperEnv(
        SC, sbs=SBS, start=(2.0, 148.0, SC.h_min + 1.0), episode_steps=400, outage_method="mc", outage_samples=16
    )
    env.reset(seed=0)
    rng = np.random.default_rng(4)
    pos = env.position
    stops = 0
    for k in range(400):
        # inside and outside the unit ball, and long runs towards the corners and faces
        a = rng.uniform(-1, 1, 3) if k % 3 else np.sign(rng.uniform(-1, 1, 3)) * rng.uniform(0.5, 1, 3)
        a = a.astype(np.float32)
        obs, _, _, _, info = env.step(a)
        a64 = a.astype(np.float64)
        move = displacement_step(SC, pos, a64 * (env.max_step_m / max(1.0, float(np.linalg.norm(a64)))))
        pos = move.position
        assert np.array_equal(env.position, pos) and np.array_equal(info["stopped"], move.stopped)
        want = np.clip(normalised_position(SC, pos), -1.0, 1.0).astype(np.float32)
        assert obs.dtype == np.float32 and np.array_equal(obs, want)
        stops += int(move.stopped.any())
    assert stops > 20  # the faces were hit
