"""The reward is -ln of the core's network outage at the new position with the episode's
seed (common random numbers), and the observation's outage features decode to it."""

import math

import numpy as np
import pytest

import thzcore
from thzcore.envs import UavThzEnv, UavThzPaperEnv

SAMPLES = 512


def _core_reward(env, info):
    slots = np.flatnonzero(info["active_mask"])
    res = thzcore.outage(
        env.scenario,
        info["position"],
        info["sbs_positions"][slots],
        samples=SAMPLES,
        seed=info["outage_seed"],
        geometry=env.geometry,
        antennas=slots,
        **env.outage_options,
    )
    return -math.log(max(res.max, 1e-6)), res, slots


@pytest.mark.parametrize("method", ["mc", "quadrature"])
@pytest.mark.parametrize("geometry", ["exact3d", "paper"])
def test_full_variant_reward_equals_minus_log_of_core_outage(geometry, method):
    env = UavThzEnv(
        outage_method=method,
        outage_samples=SAMPLES,
        geometry=geometry,
        horizon_changes=2,
        scenario=thzcore.Scenario(t_min=3.0, t_max=4.0),
    )
    env.reset(seed=5)
    changed = False
    for _ in range(7):
        obs, reward, _, _, info = env.step(env.action_space.sample())
        expected, res, slots = _core_reward(env, info)
        assert reward == expected
        changed |= info["changed"]
        # observation: slot features decode to the same per-link outage
        feats = obs[6:].reshape(env.scenario.m_u, 4)
        np.testing.assert_array_equal(feats[:, 2], info["active_mask"].astype(np.float32))
        decoded = 10.0 ** (3.0 * (feats[slots, 3].astype(np.float64) - 1.0))
        np.testing.assert_allclose(decoded, np.maximum(res.per_link, 1e-6), rtol=1e-5)
        np.testing.assert_allclose(info["per_link_stderr"][slots], res.stderr)
        assert info["qos"] == bool(np.all(res.per_link < env.scenario.p_out_th))
    assert changed  # one of the checked steps had a new topology


@pytest.mark.parametrize("method", ["mc", "quadrature"])
def test_paper_variant_reward_equals_minus_log_of_core_outage(method):
    sbs = np.array([[40.0, 40.0], [110.0, 50.0], [70.0, 120.0]])
    env = UavThzPaperEnv(sbs=sbs, outage_method=method, outage_samples=SAMPLES)
    env.reset(seed=1)
    for _ in range(5):
        _, reward, _, _, info = env.step(env.action_space.sample())
        expected, _, slots = _core_reward(env, info)
        np.testing.assert_array_equal(slots, np.arange(3))
        assert reward == expected


def test_common_random_numbers_hovering_gives_identical_rewards_within_an_episode():
    """Monte Carlo rewards (the quadrature has no draws to share): hovering gives the same
    reward at every step of an episode, although another seed at the same point does not."""
    env = UavThzPaperEnv(outage_method="mc", outage_samples=SAMPLES)
    _, info = env.reset(seed=3)
    _, r1, _, _, info = env.step(np.array([0.3, -0.2, 0.1], dtype=np.float32))
    rewards = [env.step(np.zeros(3, dtype=np.float32))[1] for _ in range(4)]
    assert rewards == [r1] * 4  # same position, same draws: no fresh Monte Carlo noise
    # the control: the estimate at that point does depend on the seed (so equality above is CRN)
    sbs, pos = info["sbs_positions"][info["active_mask"]], info["position"]
    others = {thzcore.outage(env.scenario, pos, sbs, SAMPLES, seed=s).max for s in range(5)}
    assert len(others) > 1


def test_fresh_outage_seed_each_episode_unless_fixed():
    env = UavThzPaperEnv(outage_method="mc", outage_samples=16)
    seeds = {env.reset()[1]["outage_seed"] for _ in range(5)}
    assert len(seeds) == 5
    fixed = UavThzPaperEnv(outage_method="mc", outage_samples=16, outage_seed=77)
    assert {fixed.reset()[1]["outage_seed"] for _ in range(3)} == {77}


def test_reward_floor_when_no_draw_is_in_outage():
    # one SBS straight below, LoS sure to double precision (steep Al-Hourani curve: 1 - P_LoS
    # ~ 9.6 exp(-800)), no jitter, no interference, SNR ~ 20 dB above the 5 dB threshold:
    # no draw is in outage, P_out = 0 and the reward is the floor -ln(1e-6)
    sc = thzcore.Scenario(los_b=10.0, sigma_theta_deg=0.0)
    env = UavThzPaperEnv(sc, sbs=[[75.0, 75.0]], start=(75.0, 75.0, 50.0), outage_method="mc", outage_samples=SAMPLES)
    _, info = env.reset(seed=0)
    assert info["outage"] == 0.0
    _, reward, _, _, info = env.step(np.zeros(3, dtype=np.float32))
    assert reward == pytest.approx(-math.log(1e-6)) == pytest.approx(13.815510557964274)
    assert info["qos"]


def test_outage_method_is_passed_through_to_the_core(monkeypatch):
    import thzcore.envs._common as common
    from thzcore.outage import METHODS

    seen = []
    real = common.outage

    def spy(*args, **kwargs):
        seen.append(kwargs["method"])
        return real(*args, **kwargs)

    monkeypatch.setattr(common, "outage", spy)
    for method in METHODS:  # every estimator the core offers (picks up new ones)
        env = UavThzPaperEnv(outage_samples=SAMPLES, outage_method=method)
        env.reset(seed=2)
        _, reward, _, _, info = env.step(np.array([0.2, 0.1, 0.0], dtype=np.float32))
        slots = np.flatnonzero(info["active_mask"])
        res = real(
            env.scenario,
            info["position"],
            info["sbs_positions"][slots],
            samples=SAMPLES,
            seed=info["outage_seed"],
            antennas=slots,
            **env.outage_options,
        )
        assert env.outage_options["method"] == method
        assert reward == -math.log(max(res.max, 1e-6))
        assert seen[-2:] == [method, method]
