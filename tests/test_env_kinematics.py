"""docs/model.md#motion holds at every step: acceleration and speed limits, a displacement
consistent with the motion, the box never left. The full variant brakes before every
face (|a| <= a_max at the walls too, issue 13); the paper variant keeps the altitude rule."""

import numpy as np
import pytest

import thzcore
from thzcore.envs import UavThzEnv, UavThzPaperEnv, accel_step, displacement_step
from thzcore.kinematics import BRAKING_SHARE, admissible_box, braking_distance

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


def test_an_unsafe_state_given_directly_falls_back_to_the_altitude_rule():
    # 1 m below h_max climbing at 3 m/s: no acceleration within the reserve stops in time,
    # a state the env never reaches (it starts at rest), so the altitude rule catches the move
    p, v = np.array([75.0, 75.0, SC.h_max - 1.0]), np.array([1.0, 0.0, 3.0])
    step = accel_step(SC, p, v, np.array([0.0, 0.0, 1.0]))
    assert step.position[2] == p[2] and step.velocity[2] == 0.0 and step.stopped[2]
    assert step.position[0] == pytest.approx(p[0] + v[0] * SC.dt)  # the other axes move on
    low = displacement_step(SC, np.array([75.0, 75.0, SC.h_min + 0.5]), np.array([1.0, 0.0, -2.0]))
    assert low.position[2] == SC.h_min + 0.5 and low.position[0] == 76.0 and low.stopped[2]


def test_an_unsafe_state_given_directly_falls_back_to_the_edge_stop():
    step = accel_step(SC, np.array([1.0, 149.0, 60.0]), np.array([-3.0, 3.0, 0.0]), np.zeros(3))
    np.testing.assert_array_equal(step.position, [0.0, SC.area_m, 60.0])
    np.testing.assert_array_equal(step.velocity, [0.0, 0.0, 0.0])
    np.testing.assert_array_equal(step.stopped, [True, True, False])


def _simulated_braking(u: float, b: float, dt: float) -> float:
    """Distance to rest braking at b per step, the last step stopping exactly: by stepping."""
    x = 0.0
    while u > 0.0:
        a = min(b, u / dt)
        x += u * dt - 0.5 * a * dt * dt
        u -= a * dt
    return x


@pytest.mark.parametrize("dt", [1.0, 0.1, 0.37])
def test_braking_distance_is_the_distance_of_stepwise_braking(dt):
    b = BRAKING_SHARE * SC.a_max
    for u in np.linspace(0.0, 12.0, 97):
        assert braking_distance(float(u), b, dt) == pytest.approx(_simulated_braking(float(u), b, dt), abs=1e-9)
    # and tends to u^2 / (2 b) as dt -> 0
    assert braking_distance(8.0, b, 1e-4) == pytest.approx(64.0 / (2 * b), rel=1e-3)


def _drive(start, direction, steps=200, sc=SC):
    """Full thrust along ``direction`` from rest; every step is checked."""
    p, v = np.asarray(start, dtype=float), np.zeros(3)
    a = sc.a_max * np.asarray(direction, dtype=float) / np.linalg.norm(direction)
    worst_dv = 0.0
    for _ in range(steps):
        step = accel_step(sc, p, v, a)
        dv = float(np.linalg.norm(step.velocity - v))
        worst_dv = max(worst_dv, dv)
        assert not step.stopped.any(), "a boundary stopped the UAV"
        assert np.linalg.norm(step.acceleration) <= sc.a_max * (1 + 1e-12)
        assert np.linalg.norm(step.velocity) <= sc.v_max * (1 + 1e-12)
        assert thzcore.kinematics.in_flight_box(sc, step.position)
        # a consistent constant-acceleration step
        np.testing.assert_allclose(step.position - p, 0.5 * (v + step.velocity) * sc.dt, atol=1e-9)
        p, v = step.position, step.velocity
    return p, v, worst_dv


FACES = [(0, +1), (0, -1), (1, +1), (1, -1), (2, +1), (2, -1)]


@pytest.mark.parametrize("axis, sign", FACES, ids=["+x", "-x", "+y", "-y", "+z", "-z"])
def test_full_thrust_into_each_face_brakes_within_a_max_and_rests_at_the_face(axis, sign):
    direction = np.zeros(3)
    direction[axis] = sign
    centre = np.array([SC.area_m / 2, SC.area_m / 2, (SC.h_min + SC.h_max) / 2])
    p, v, worst_dv = _drive(centre, direction)
    face = [(0.0, SC.area_m), (0.0, SC.area_m), (SC.h_min, SC.h_max)][axis][(sign + 1) // 2]
    assert abs(p[axis] - face) < 0.01 and np.linalg.norm(v) < 0.01  # at rest at the face
    assert worst_dv <= SC.a_max * SC.dt * (1 + 1e-12)
    # it did reach full speed on the way (the reserve does not cripple the approach)
    assert worst_dv == pytest.approx(SC.a_max * SC.dt)


@pytest.mark.parametrize("corner", [(1, 1, 1), (-1, -1, -1), (1, -1, 1), (-1, 1, -1)])
def test_full_thrust_into_a_corner_brakes_three_axes_within_a_max(corner):
    centre = np.array([SC.area_m / 2, SC.area_m / 2, (SC.h_min + SC.h_max) / 2])
    p, v, _ = _drive(centre, corner, steps=300)
    lo, hi = np.array([0.0, 0.0, SC.h_min]), np.array([SC.area_m, SC.area_m, SC.h_max])
    target = np.where(np.array(corner) > 0, hi, lo)
    assert np.max(np.abs(p - target)) < 0.05 and np.linalg.norm(v) < 0.05


def test_full_thrust_into_a_face_with_a_fine_control_step():
    sc = SC.replace(dt=0.1, a_max=6.0, v_max=12.0)
    p, v, worst_dv = _drive([5.0, 75.0, 80.0], [-1.0, 0.0, 0.0], steps=400, sc=sc)
    assert abs(p[0]) < 0.01 and np.linalg.norm(v) < 0.01
    assert worst_dv <= sc.a_max * sc.dt * (1 + 1e-12)


def test_the_safe_set_is_kept_from_random_states_and_commands():
    rng = np.random.default_rng(3)
    b = BRAKING_SHARE * SC.a_max
    lo, hi = np.array([0.0, 0.0, SC.h_min]), np.array([SC.area_m, SC.area_m, SC.h_max])

    def safe(p, v):
        ahead = np.where(v > 0, hi - p, p - lo)
        return all(braking_distance(abs(float(u)), b, SC.dt) <= d + 1e-9 for u, d in zip(v, ahead, strict=True))

    checked = 0
    while checked < 3000:
        p = rng.uniform(lo, hi)
        v = thzcore.kinematics.clip_norm(rng.normal(0, SC.v_max, 3), SC.v_max)
        if not safe(p, v):
            continue
        _, _, is_safe = admissible_box(SC, p, v)
        assert is_safe
        a = thzcore.kinematics.clip_norm(rng.uniform(-1, 1, 3) * SC.a_max * 1.5, SC.a_max)
        step = accel_step(SC, p, v, a)
        assert not step.stopped.any() and safe(step.position, step.velocity)
        assert np.linalg.norm(step.acceleration) <= SC.a_max * (1 + 1e-12)
        assert np.all(step.position >= lo) and np.all(step.position <= hi)
        # the command is kept whenever it is admissible
        if not step.braked.any() and np.linalg.norm(v + a * SC.dt) <= SC.v_max:
            np.testing.assert_array_equal(step.acceleration, (v + a * SC.dt - v) / SC.dt)
        checked += 1


def _check_full_step(before_p, before_v, info):
    p, v, stopped = info["position"], info["velocity"], info["stopped"]
    dt = SC.dt
    assert not stopped.any()  # the braking constraint leaves nothing for a boundary to stop
    assert np.linalg.norm(v) <= SC.v_max + TOL
    assert 0.0 <= p[0] <= SC.area_m and 0.0 <= p[1] <= SC.area_m
    assert SC.h_min <= p[2] <= SC.h_max
    # |a| <= a_max from successive velocities, on every axis and every step
    assert np.linalg.norm(v - before_v) <= SC.a_max * dt + TOL
    # constant effective acceleration over the step: displacement = mean velocity x dt
    np.testing.assert_allclose(p - before_p, 0.5 * (before_v + v) * dt, atol=1e-9)


def test_random_rollout_of_full_variant_respects_the_limits_at_every_step():
    env = UavThzEnv(outage_method="mc", outage_samples=8, horizon_changes=10**6)
    _, info = env.reset(seed=11)
    rng = np.random.default_rng(5)
    braked = np.zeros(3, dtype=int)
    closest = np.full(3, np.inf)
    worst = 0.0
    for k in range(2000):
        # bias the actions in long runs so that every face gets approached
        bias = np.array([np.sin(k / 97.0), np.cos(k / 131.0), np.sin(k / 53.0)])
        action = np.clip(bias + rng.uniform(-0.6, 0.6, 3), -1.0, 1.0).astype(np.float32)
        before_p, before_v = info["position"], info["velocity"]
        obs, _, terminated, truncated, info = env.step(action)
        assert not terminated and not truncated
        _check_full_step(before_p, before_v, info)
        worst = max(worst, float(np.linalg.norm(info["velocity"] - before_v)) / SC.dt)
        braked += info["braked"]
        p = info["position"]
        closest = np.minimum(closest, np.minimum(p - [0, 0, SC.h_min], [SC.area_m, SC.area_m, SC.h_max] - p))
        # the observation decodes to the state: position over the box, velocity over v_max
        sc = env.scenario
        lo, hi = np.array([0.0, 0.0, sc.h_min]), np.array([sc.area_m, sc.area_m, sc.h_max])
        np.testing.assert_allclose(lo + (obs[0:3] + 1.0) / 2.0 * (hi - lo), info["position"], atol=1e-4)
        np.testing.assert_allclose(obs[3:6] * sc.v_max, info["velocity"], atol=1e-5)
    assert np.all(braked > 0), braked  # the braking constraint acted on every axis
    assert np.all(closest < 1.0), closest  # and the UAV still got within a metre of a face on each
    assert worst <= SC.a_max * (1 + 1e-9), worst  # the issue measured 8.25 m/s^2 here before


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
