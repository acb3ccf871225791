"""The vector env equals N independent envs seeded alike, with one core call per step."""

import numpy as np
import pytest

import thzcore
import thzcore.envs.full as full_module
from thzcore.envs import UavThzEnv, UavThzVectorEnv

FAST = thzcore.Scenario(t_min=3.0, t_max=6.0)
KW = dict(scenario=FAST, outage_method="mc", outage_samples=64, horizon_changes=2)


def test_vector_env_matches_independent_envs_including_autoreset(monkeypatch):
    n, steps, seeds = 3, 30, [10, 20, 30]
    calls = []
    real = full_module.evaluate_states

    def counting(env, states, *args, **kwargs):
        if env in vec.envs:  # the vector env's calls (the lone envs below make their own)
            calls.append(len(states))
        return real(env, states, *args, **kwargs)

    monkeypatch.setattr(full_module, "evaluate_states", counting)
    vec = UavThzVectorEnv(n, outage_seed=123, **KW)
    singles = [UavThzEnv(outage_seed=123, **KW) for _ in range(n)]
    obs, _ = vec.reset(seed=seeds)
    assert calls == [n]
    for i, env in enumerate(singles):
        o, _ = env.reset(seed=seeds[i])
        np.testing.assert_array_equal(obs[i], o)
    actions = np.random.default_rng(0).uniform(-1, 1, (steps, n, 3)).astype(np.float32)
    resets = 0
    for k in range(steps):
        obs, rew, term, trunc, info = vec.step(actions[k])
        for i, env in enumerate(singles):
            o, r, te, tr, inf = env.step(actions[k, i])
            assert r == rew[i] and te == term[i] and tr == trunc[i]
            if tr:  # same-step autoreset: the ended episode's last obs/info move to final_*
                np.testing.assert_array_equal(info["final_obs"][i], o)
                np.testing.assert_array_equal(info["final_info"]["position"][i], inf["position"])
                assert info["final_info"]["outage"][i] == inf["outage"]
                o, inf = env.reset()
                resets += 1
            np.testing.assert_array_equal(obs[i], o)
            np.testing.assert_array_equal(info["position"][i], inf["position"])
            np.testing.assert_array_equal(info["per_link_outage"][i], inf["per_link_outage"])
        assert len(calls) == k + 2  # ONE batched outage call per step ...
        assert calls[-1] == n + int(trunc.sum())  # ... that also holds the autoreset states
    assert resets >= 2


def test_vector_env_shares_one_outage_seed_drawn_from_the_reset_seed():
    a = UavThzVectorEnv(2, **KW)
    a.reset(seed=5)
    b = UavThzVectorEnv(2, **KW)
    b.reset(seed=5)
    assert a.outage_seed == b.outage_seed is not None
    assert all(env.outage_seed == a.outage_seed for env in a.envs)
    obs, _ = a.reset(seed=6)
    assert a.outage_seed != b.outage_seed
    assert obs.shape == (2, 6 + 4 * FAST.m_u) and obs.dtype == np.float32


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(num_envs=0), "num_envs"),
        (dict(num_envs=2, outage_seed=-1), "outage_seed"),
        (dict(num_envs=2, render_mode="rgb_array"), "render_mode"),
        (dict(num_envs=2, horizon_changes=0), "horizon_changes"),
    ],
)
def test_vector_env_bad_arguments_raise_value_error(kwargs, match):
    with pytest.raises(ValueError, match=match):
        UavThzVectorEnv(**kwargs)


def test_vector_env_rejects_wrong_action_shape():
    vec = UavThzVectorEnv(2, outage_seed=0, **KW)
    vec.reset(seed=0)
    with pytest.raises(ValueError, match="actions"):
        vec.step(np.zeros((3, 3), dtype=np.float32))


def test_vector_env_bad_action_moves_no_copy():
    vec = UavThzVectorEnv(2, outage_seed=0, **KW)
    _, info = vec.reset(seed=0)
    with pytest.raises(ValueError, match="action"):
        vec.step(np.array([[0.5, 0.5, 0.5], [2.0, 0.0, 0.0]], dtype=np.float32))
    np.testing.assert_array_equal([env.position for env in vec.envs], info["position"])


def test_sb3_vec_env_matches_dummy_vec_env_of_single_envs():
    from stable_baselines3.common.vec_env import DummyVecEnv

    from thzcore.envs.sb3 import UavThzSb3VecEnv

    n = 2
    ours = UavThzSb3VecEnv(n, outage_seed=9, **KW)
    ref = DummyVecEnv([lambda: UavThzEnv(outage_seed=9, **KW) for _ in range(n)])
    ours.seed(4)
    ref.seed(4)
    np.testing.assert_array_equal(ours.reset(), ref.reset())
    actions = np.random.default_rng(2).uniform(-1, 1, (25, n, 3)).astype(np.float32)
    dones_seen = 0
    for a in actions:
        o1, r1, d1, i1 = ours.step(a)
        o2, r2, d2, i2 = ref.step(a)
        np.testing.assert_array_equal(o1, o2)
        np.testing.assert_array_equal(r1, r2)
        np.testing.assert_array_equal(d1, d2)
        for x, y, done in zip(i1, i2, d1, strict=True):
            assert x["TimeLimit.truncated"] == y["TimeLimit.truncated"]
            if done:
                np.testing.assert_array_equal(x["terminal_observation"], y["terminal_observation"])
        dones_seen += int(d1.sum())
    assert dones_seen >= 1
    assert ours.get_attr("horizon_changes") == [2, 2]
