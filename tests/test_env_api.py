"""The envs follow the Gymnasium and stable-baselines3 APIs, are registered, and render."""

import subprocess
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import thzcore.envs as envs

IDS = [envs.FULL_ID, envs.PAPER_ID]


@pytest.mark.parametrize("env_id", IDS)
def test_gymnasium_env_checker_passes(env_id):
    env = gym.make(env_id, outage_method="mc", outage_samples=64)  # through make: the checker also tries render modes
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the checker reports API problems as warnings
        gym_check_env(env.unwrapped)


@pytest.mark.parametrize("env_id", IDS)
def test_sb3_env_checker_passes(env_id):
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # SB3 reports unsupported spaces etc. as warnings
        sb3_check_env(gym.make(env_id, outage_method="mc", outage_samples=64).unwrapped, warn=True)


@pytest.mark.parametrize("cls", [envs.UavThzEnv, envs.UavThzPaperEnv])
def test_spaces_are_float32_unit_boxes(cls):
    env = cls(outage_method="mc", outage_samples=16)
    for space in (env.observation_space, env.action_space):
        assert space.dtype == np.float32
        assert np.all(space.low == -1.0) and np.all(space.high == 1.0)
    assert env.action_space.shape == (3,)


def test_default_full_observation_has_six_plus_four_per_antenna():
    env = envs.UavThzEnv(outage_method="mc", outage_samples=16)
    assert env.observation_space.shape == (6 + 4 * env.scenario.m_u,)


def test_registered_ids_build_the_two_variants():
    assert isinstance(gym.make(envs.FULL_ID).unwrapped, envs.UavThzEnv)
    assert isinstance(gym.make(envs.PAPER_ID).unwrapped, envs.UavThzPaperEnv)
    # the module:id form imports and registers in one go
    assert isinstance(gym.make("thzcore.envs:thzcore/UavThz-v0").unwrapped, envs.UavThzEnv)


def test_core_package_imports_without_gymnasium():
    code = "import sys, thzcore; assert 'gymnasium' not in sys.modules and 'thzcore.envs' not in sys.modules"
    subprocess.run([sys.executable, "-c", code], check=True)


@pytest.mark.parametrize("cls", [envs.UavThzEnv, envs.UavThzPaperEnv])
def test_rgb_array_render_is_an_image_that_changes_with_the_path(cls):
    env = cls(outage_method="mc", outage_samples=16, render_mode="rgb_array", render_size=(160, 120))
    env.reset(seed=3)
    first = env.render()
    assert first.shape == (120, 160, 3) and first.dtype == np.uint8
    assert first.min() < 100 < first.max()  # not a blank canvas
    for _ in range(3):
        env.step(np.array([1.0, 1.0, 0.0], dtype=np.float32))
    assert not np.array_equal(env.render(), first)


def test_render_is_none_without_render_mode():
    env = envs.UavThzPaperEnv(outage_method="mc", outage_samples=16)
    env.reset(seed=0)
    assert env.render() is None
