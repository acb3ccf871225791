"""docs/model.md#motion holds at every step: acceleration and speed limits, a displacement
consistent with the motion, the altitude rule (docs/model.md#motion) and x, y inside the area."""

import numpy as np
import pytest

import thzcore
from thzcore.envs import UavThzEnv, UavThzPaperEnv, accel_step, displacement_step

SC = thzcore.Scenario()
TOL = 1e-9


def test_free_motion_is_constant_acceleration():
    p, v, a = np.array([50.0, 60.0, 70.0]), np.array([1.0, -2.0, 0.5]), np.array([2.0, 1.0, -1.0])
    step = accel_step(SC, p, v, a)
    dt = SC.dt
    np.testing.assert_allclose(step.velocity, v + a * dt, rtol=0, atol=1e-12)
    np.testing.assert_allclose(step.position, p + v * dt + 0.5 * a * dt**2, rtol=0, atol=1e-12)
    assert not step.stopped.any()


def test_speed_limit_projects_velocity_and_keeps_displacement_consistent():
    # at full speed along x, full thrust along x: the speed cannot grow, the UAV cruises
    p, v = np.array([20.0, 75.0, 80.0]), np.array([SC.v_max, 0.0, 0.0])
    step = accel_step(SC, p, v, np.array([SC.a_max, 0.0, 0.0]))
    np.testing.assert_allclose(step.velocity, v, atol=1e-12)
    np.testing.assert_allclose(step.position, p + v * SC.dt, atol=1e-12)
    # sideways thrust at full speed: |v'| = v_max along the projected direction, a_e = (v' - v) / dt
    step = accel_step(SC, p, v, np.array([0.0, SC.a_max, 0.0]))
    expected_v = np.array([SC.v_max, SC.a_max * SC.dt, 0.0]) * SC.v_max / np.hypot(SC.v_max, SC.a_max * SC.dt)
    np.testing.assert_allclose(step.velocity, expected_v, atol=1e-12)
    np.testing.assert_allclose(step.position, p + 0.5 * (v + expected_v) * SC.dt, atol=1e-12)
    assert np.linalg.norm(step.acceleration) <= SC.a_max + TOL


def test_altitude_rule_keeps_old_altitude_and_zeroes_vertical_speed():
    p, v = np.array([75.0, 75.0, SC.h_max - 1.0]), np.array([1.0, 0.0, 3.0])
    step = accel_step(SC, p, v, np.array([0.0, 0.0, 1.0]))
    assert step.position[2] == p[2] and step.velocity[2] == 0.0 and step.stopped[2]
    assert step.position[0] == pytest.approx(p[0] + v[0] * SC.dt)  # the other axes move on
    low = displacement_step(SC, np.array([75.0, 75.0, SC.h_min + 0.5]), np.array([1.0, 0.0, -2.0]))
    assert low.position[2] == SC.h_min + 0.5 and low.position[0] == 76.0 and low.stopped[2]


def test_leaving_the_area_stops_at_the_edge():
    step = accel_step(SC, np.array([1.0, 149.0, 60.0]), np.array([-3.0, 3.0, 0.0]), np.zeros(3))
    np.testing.assert_array_equal(step.position, [0.0, SC.area_m, 60.0])
    np.testing.assert_array_equal(step.velocity, [0.0, 0.0, 0.0])
    np.testing.assert_array_equal(step.stopped, [True, True, False])


def _check_full_step(before_p, before_v, info):
    p, v, stopped = info["position"], info["velocity"], info["stopped"]
    dt = SC.dt
    assert np.linalg.norm(v) <= SC.v_max + TOL
    assert 0.0 <= p[0] <= SC.area_m and 0.0 <= p[1] <= SC.area_m
    assert SC.h_min <= p[2] <= SC.h_max
    dv = v - before_v
    free = ~stopped
    # |a| <= a_max from successive velocities (boundary stops zero a component by rule)
    assert np.linalg.norm(dv[free]) <= SC.a_max * dt + TOL
    assert np.all(v[stopped] == 0.0)
    if not stopped.any():
        # constant effective acceleration over the step: displacement = mean velocity x dt
        np.testing.assert_allclose(p - before_p, 0.5 * (before_v + v) * dt, atol=1e-9)
    if stopped[2]:
        assert p[2] == before_p[2]  # (docs/model.md#motion)
    else:
        assert p[2] == pytest.approx(before_p[2] + 0.5 * (before_v[2] + v[2]) * dt, abs=1e-9)


def test_random_rollout_of_full_variant_respects_the_limits_at_every_step():
    env = UavThzEnv(outage_method="mc", outage_samples=8, horizon_changes=10**6)
    _, info = env.reset(seed=11)
    rng = np.random.default_rng(5)
    stops = np.zeros(3, dtype=int)
    for k in range(2000):
        # bias the actions in long runs so that every boundary gets hit
        bias = np.array([np.sin(k / 97.0), np.cos(k / 131.0), np.sin(k / 53.0)])
        action = np.clip(bias + rng.uniform(-0.6, 0.6, 3), -1.0, 1.0).astype(np.float32)
        before_p, before_v = info["position"], info["velocity"]
        obs, _, terminated, truncated, info = env.step(action)
        assert not terminated and not truncated
        _check_full_step(before_p, before_v, info)
        stops += info["stopped"]
        # the observation decodes to the state: position over the box, velocity over v_max
        sc = env.scenario
        lo, hi = np.array([0.0, 0.0, sc.h_min]), np.array([sc.area_m, sc.area_m, sc.h_max])
        np.testing.assert_allclose(lo + (obs[0:3] + 1.0) / 2.0 * (hi - lo), info["position"], atol=1e-4)
        np.testing.assert_allclose(obs[3:6] * sc.v_max, info["velocity"], atol=1e-5)
    assert np.all(stops > 0), stops  # every boundary rule was exercised


def test_random_rollout_of_paper_variant_respects_step_bound_and_altitude_rule():
    env = UavThzPaperEnv(outage_method="mc", outage_samples=8, episode_steps=10)
    rng = np.random.default_rng(9)
    start = np.array([10.0, 140.0, SC.h_min + 3.0])
    env.set_start(start)
    _, info = env.reset(seed=0)
    z_stops = 0
    for _ in range(2000):
        a = rng.uniform(-1.0, 1.0, 3)
        before = info["position"]
        _, _, terminated, truncated, info = env.step(a.astype(np.float32))
        p = info["position"]
        d = a.astype(np.float32).astype(np.float64)
        d = d * SC.max_step_m / max(1.0, np.linalg.norm(d))
        assert np.linalg.norm(p - before) <= SC.max_step_m + TOL
        np.testing.assert_allclose(p[:2], np.clip(before[:2] + d[:2], 0.0, SC.area_m), atol=1e-9)
        z_new = before[2] + d[2]
        if SC.h_min <= z_new <= SC.h_max:
            assert p[2] == pytest.approx(z_new, abs=1e-9)
        else:
            assert p[2] == before[2]
            z_stops += 1
        if truncated:
            _, info = env.reset()
            np.testing.assert_array_equal(info["position"], start)
    assert z_stops > 0


def test_full_variant_action_is_scaled_into_the_a_max_ball():
    env = UavThzEnv(outage_method="mc", outage_samples=8, start=(75.0, 75.0, 80.0))
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.array([1.0, 1.0, 1.0], dtype=np.float32))
    # from rest: v = a dt with |a| = a_max along the diagonal
    np.testing.assert_allclose(info["velocity"], np.full(3, SC.a_max / np.sqrt(3.0)) * SC.dt, atol=1e-12)
    _, _, _, _, info = env.step(np.array([0.5, 0.0, 0.0], dtype=np.float32))
    assert info["acceleration"][0] == pytest.approx(0.5 * SC.a_max)
