"""The full env's ``allocate=`` option: reward = outage under the allocation, warm starts, vector env."""

from __future__ import annotations

import math

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import thzcore
from thzcore.envs._common import REWARD_QUADRATURE_RTOL
from thzcore.envs.full import UavThzEnv
from thzcore.envs.vector import UavThzVectorEnv


def actions(n: int, seed: int = 0) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    return [rng.uniform(-1, 1, 3).astype(np.float32) for _ in range(n)]


def test_check_env_passes_with_allocation():
    check_env(UavThzEnv(allocate="power,size"), skip_render_check=True)


def test_reward_is_the_outage_under_the_reported_allocation():
    env = UavThzEnv(allocate="power,size")
    env.reset(seed=4)
    sc = env.scenario
    for a in actions(6):
        _, reward, _, truncated, info = env.step(a)
        slots = np.flatnonzero(info["active_mask"])
        pt = [0.01] * sc.m_u
        n = [20] * sc.m_u
        for s in slots:
            pt[s] = float(info["allocation_pt_w"][s])
            n[s] = int(info["allocation_n_uav"][s])
        sbs = info["sbs_positions"][slots]
        again = thzcore.outage(
            sc.replace(pt_w=pt, n_uav=n),
            info["position"],
            sbs,
            antennas=slots,
            method="quadrature",
            rtol=REWARD_QUADRATURE_RTOL,
        )
        assert reward == pytest.approx(-math.log(max(again.max, 1e-6)), abs=1e-12)
        assert np.all(info["allocation_pt_w"][slots] <= 0.01) and np.all(info["allocation_n_uav"][slots] >= 8)
        if truncated:
            break


def test_allocation_never_lowers_the_reward_and_warm_steps_are_cheaper():
    plain, alloc = UavThzEnv(), UavThzEnv(allocate="power")
    plain.reset(seed=7)
    alloc.reset(seed=7)
    warm = cold = 0
    for a in actions(12, seed=1):
        _, r_plain, _, t1, _ = plain.step(a)
        _, r_alloc, _, t2, info = alloc.step(a)
        assert t1 == t2
        # the allocation starts at the scenario's powers: it can only do better
        assert r_alloc >= r_plain
        slots = np.flatnonzero(info["active_mask"])
        fresh = thzcore.allocate(
            alloc.scenario,
            info["position"],
            info["sbs_positions"][slots],
            power=True,
            size=False,
            antennas=slots,
            rtol=REWARD_QUADRATURE_RTOL,
            least_power=False,
        )
        warm += info["allocation_evaluations"]
        cold += fresh.evaluations
    assert warm < cold


def test_vector_env_with_allocation_matches_lone_copies():
    acts = [np.stack([a, b]) for a, b in zip(actions(30, 2), actions(30, 3), strict=True)]
    vec = UavThzVectorEnv(2, outage_seed=1, allocate="power", horizon_changes=1)
    vec.reset(seed=3)
    got = np.array([vec.step(a)[1] for a in acts])
    for i in range(2):
        env = UavThzEnv(outage_seed=1, allocate="power", horizon_changes=1)
        env.reset(seed=3 + i)
        want = []
        for a in acts:
            _, r, _, truncated, _ = env.step(a[i])
            want.append(r)
            if truncated:
                env.reset()
        np.testing.assert_array_equal(got[:, i], want)


@pytest.mark.parametrize(
    "kwargs, error",
    [
        ({"allocate": "speed"}, ValueError),
        ({"allocate": "power,size,height"}, ValueError),
        ({"allocate": 3}, TypeError),
        ({"allocate": "power", "outage_method": "mc"}, ValueError),
        ({"allocate": "size", "allocate_window": -1}, ValueError),
    ],
)
def test_bad_allocate_arguments(kwargs, error):
    with pytest.raises(error):
        UavThzEnv(**kwargs)
