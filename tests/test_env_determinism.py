"""The same seed gives the same episode: trajectory, rewards and topology changes."""

import numpy as np

import thzcore
from thzcore.envs import UavThzEnv, UavThzPaperEnv

FAST = thzcore.Scenario(t_min=4.0, t_max=9.0)


def _rollout(env, seed, steps, action_seed):
    actions = np.random.default_rng(action_seed).uniform(-1, 1, (steps, 3)).astype(np.float32)
    obs, info = env.reset(seed=seed)
    out = {"obs": [obs], "reward": [], "pos": [info["position"]], "sbs": [info["sbs_positions"]], "trunc": []}
    for a in actions:
        obs, reward, _, truncated, info = env.step(a)
        out["obs"].append(obs)
        out["reward"].append(reward)
        out["pos"].append(info["position"])
        out["sbs"].append(info["sbs_positions"])
        out["trunc"].append(truncated)
        if truncated:
            obs, info = env.reset()
            out["obs"].append(obs)
            out["pos"].append(info["position"])
    out["changes"] = list(env.topology.changes) if isinstance(env, UavThzEnv) else []
    return {k: np.array(v) if k != "changes" else v for k, v in out.items()}


def test_full_variant_same_seed_same_episode():
    a = _rollout(UavThzEnv(FAST, outage_method="mc", outage_samples=32, horizon_changes=3), 42, 60, 0)
    b = _rollout(UavThzEnv(FAST, outage_method="mc", outage_samples=32, horizon_changes=3), 42, 60, 0)
    for key in ("obs", "reward", "pos", "sbs", "trunc"):
        np.testing.assert_array_equal(a[key], b[key])
    assert a["changes"] == b["changes"]
    assert a["trunc"].any()  # the rollout crossed an episode boundary (autoreset path covered)
    c = _rollout(UavThzEnv(FAST, outage_method="mc", outage_samples=32, horizon_changes=3), 43, 60, 0)
    assert not np.array_equal(a["pos"][0], c["pos"][0])
    assert not np.array_equal(a["reward"], c["reward"])


def test_paper_variant_same_seed_same_episode_and_fixed_topology():
    a = _rollout(UavThzPaperEnv(outage_method="mc", outage_samples=32, topology_seed=3), 7, 25, 1)
    b = _rollout(UavThzPaperEnv(outage_method="mc", outage_samples=32, topology_seed=3), 7, 25, 1)
    for key in ("obs", "reward", "pos", "sbs"):
        np.testing.assert_array_equal(a[key], b[key])
    assert (a["sbs"] == a["sbs"][0]).all()  # one topology for the env's life
    other = UavThzPaperEnv(outage_method="mc", outage_samples=32, topology_seed=4)
    assert not np.array_equal(other.sbs, UavThzPaperEnv(topology_seed=3).sbs)


def test_paper_start_point_persists_across_resets_until_moved():
    env = UavThzPaperEnv(outage_method="mc", outage_samples=16)
    sc = env.scenario
    default = np.array([sc.area_m / 2, sc.area_m / 2, (sc.h_min + sc.h_max) / 2])
    for seed in (0, 1, None):
        _, info = env.reset(seed=seed)
        np.testing.assert_array_equal(info["position"], default)
        for _ in range(env.episode_steps):
            env.step(env.action_space.sample())
    env.set_start([10.0, 20.0, 40.0])
    for _ in range(2):
        _, info = env.reset()
        np.testing.assert_array_equal(info["position"], [10.0, 20.0, 40.0])
    truncs = [env.step(env.action_space.sample())[3] for _ in range(10)]
    assert truncs == [False] * 9 + [True]  # 10 steps per episode, truncated not terminated
