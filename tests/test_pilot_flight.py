"""The motion behind the pilot: the waypoint and velocity actions of the full env, the
tracker from any state, the oracle pilot and the dynamic-network harness every pilot
flies through (one topology sequence per seed)."""

import numpy as np
import pytest

import thzcore
from thzcore import tracker
from thzcore.actuation import actuate
from thzcore.evaluation import start_point, topology
from thzcore.mission import PointController, centroid_point, fly_mission, oracle_point
from thzcore.observation import normalised_position
from thzcore.optimum import min_time_profile

SC = thzcore.Scenario()


@pytest.mark.parametrize("distance", [2.0, 15.0, 60.0])
def test_a_held_waypoint_is_reached_at_rest_in_about_the_minimum_time(distance):
    a = np.array([40.0, 50.0, 60.0])
    goal = a + distance * np.array([0.48, 0.6, 0.64])
    action = normalised_position(SC, goal)
    pos, vel = a.copy(), np.zeros(3)
    t, arrived = 0.0, None
    for _ in range(60):
        move = actuate(SC, "waypoint", pos, vel, action)
        np.testing.assert_allclose(move.target, goal, atol=1e-9)
        assert move.max_accel <= SC.a_max + 1e-9 and np.linalg.norm(move.velocity) <= SC.v_max + 1e-9
        pos, vel = move.position, move.velocity
        t += SC.dt
        if arrived is None and np.linalg.norm(pos - goal) < 0.05 and np.linalg.norm(vel) < 0.05:
            arrived = t
    assert arrived is not None and np.linalg.norm(pos - goal) < 1e-6 and np.linalg.norm(vel) < 1e-6
    bound = min_time_profile(distance, SC.v_max, SC.a_max).total_time_s
    # Arrival is seen at the 1 s control instants: at most one step after the bound,
    # plus the tracker's braking margin.
    assert bound - 1e-9 <= arrived <= bound + SC.dt + 0.15 * bound


def test_tracker_turns_a_moving_uav_toward_a_new_target_within_the_limits():
    pos, vel = np.array([75.0, 75.0, 80.0]), np.array([8.0, 0.0, 0.0])  # full speed, +x
    goal = np.array([60.0, 90.0, 70.0])  # behind and to the side
    for _ in range(40):
        step = tracker.track_step(SC, pos, vel, goal)
        speeds = np.linalg.norm(step.velocities, axis=1)
        assert speeds.max() <= SC.v_max + 1e-9
        dv = np.diff(np.vstack([vel, step.velocities]), axis=0)
        assert np.linalg.norm(dv, axis=1).max() <= SC.a_max * SC.dt / tracker.SUBSTEPS + 1e-9
        pos, vel = step.position, step.velocity
    assert np.linalg.norm(pos - goal) < 1e-6 and np.linalg.norm(vel) < 1e-6


def test_velocity_action_reaches_the_commanded_velocity_within_a_max():
    pos, vel = np.array([75.0, 75.0, 80.0]), np.zeros(3)
    cmd = np.array([0.5, 0.0, 0.0])  # 4 m/s along x
    move = actuate(SC, "velocity", pos, vel, cmd)
    np.testing.assert_allclose(move.velocity, [4.0, 0.0, 0.0], atol=1e-12)  # a_max dt = 4 m/s: one step
    move = actuate(SC, "velocity", pos, vel, np.array([1.0, 0.0, 0.0]))
    np.testing.assert_allclose(move.velocity, [SC.a_max * SC.dt, 0.0, 0.0], atol=1e-12)  # limited by a_max


def test_full_env_waypoint_mode_passes_the_checker_and_observes_its_waypoint():
    pytest.importorskip("gymnasium")
    from gymnasium.utils.env_checker import check_env

    from thzcore.envs import UavThzEnv

    for action in ("waypoint", "velocity"):
        check_env(UavThzEnv(action=action, outage_method="mc", outage_samples=64), skip_render_check=True)
    env = UavThzEnv(action="waypoint", outage_method="mc", outage_samples=64, start=[75.0, 75.0, 80.0])
    obs, info = env.reset(seed=3)
    assert obs.shape == (33,)
    np.testing.assert_allclose(obs[6:9], normalised_position(SC, info["position"]), atol=1e-6)
    a = np.array([0.2, -0.4, 0.5], dtype=np.float32)
    obs, _, _, _, info = env.step(a)
    np.testing.assert_allclose(obs[6:9], a, atol=1e-6)
    np.testing.assert_allclose(info["target"], thzcore.observation.position_from_normalised(SC, a), atol=1e-5)


def test_full_env_with_a_fixed_topology_never_changes_it():
    pytest.importorskip("gymnasium")
    from thzcore.envs import UavThzEnv

    sbs = topology(SC, 2)
    env = UavThzEnv(action="waypoint", sbs=sbs, horizon_steps=50, outage_method="mc", outage_samples=64)
    _, info = env.reset(seed=0)
    for k in range(50):
        _, _, _, truncated, info = env.step(np.zeros(3, dtype=np.float32))
        assert not info["changed"]
        np.testing.assert_allclose(info["sbs_positions"][info["active_mask"]], sbs)
        assert truncated == (k == 49)
    with pytest.raises(ValueError, match="horizon_steps"):
        UavThzEnv(sbs=sbs)


def _same_sequence(a, b):
    assert len(a.segments) == len(b.segments)
    for sa, sb in zip(a.segments, b.segments, strict=True):
        np.testing.assert_allclose(sa["sbs"], sb["sbs"])
        assert sa["t_start_s"] == sb["t_start_s"] and sa["t_end_s"] == sb["t_end_s"]


def test_every_controller_flies_the_same_topology_sequence_for_a_seed():
    a = fly_mission(PointController("centroid 60 m", centroid_point(SC, 60.0), SC), SC, seed=11, changes=3)
    b = fly_mission(PointController("centroid", centroid_point(SC), SC), SC, seed=11, changes=3)
    _same_sequence(a, b)
    other = np.array(
        fly_mission(PointController("c", centroid_point(SC), SC), SC, seed=12, changes=1).segments[0]["sbs"]
    )
    first = np.array(a.segments[0]["sbs"])
    assert first.shape != other.shape or not np.allclose(first, other)  # another seed, another network
    # the harness judges each instant against the topology in force, as a direct call does
    k = len(a.times) // 2
    seg = a.segments[int(a.topology[k])]
    direct = thzcore.outage(SC, a.positions[k], np.array(seg["sbs"]), antennas=seg["slots"], method="quadrature")
    assert a.outage[k] == pytest.approx(direct.max, rel=1e-12)


@pytest.mark.slow
@pytest.mark.timeout(600)
def test_oracle_pilot_flies_to_each_optimum_in_about_the_minimum_time():
    flight = fly_mission(PointController("oracle pilot", oracle_point(SC), SC), SC, seed=11, changes=1)
    seg = flight.segments[0]
    opt = thzcore.optimum(SC, np.array(seg["sbs"]), start=start_point(SC), seed=0, method="quadrature")
    np.testing.assert_allclose(seg["end_point"], opt.point, atol=1e-6)
    d = np.linalg.norm(flight.positions - opt.point, axis=1)
    arrived = flight.times[np.flatnonzero(d < 0.05)[0]]
    bound = opt.flight.total_time_s
    assert bound - 1e-9 <= arrived <= bound + SC.dt + 0.15 * bound


def test_the_outage_along_a_flight_equals_one_quadrature_per_position():
    """The held-out judgement computes each distinct position once; the values must be
    those of a plain call at every position, repeats and order included."""
    from thzcore.evaluation import outage_along
    from thzcore.outage import outage_many
    from thzcore.pilot import HOVER_RTOL

    sbs = topology(SC, 1000)
    a, b, c = np.array([75.0, 75.0, 80.0]), np.array([20.0, 130.0, 40.0]), np.array([120.0, 30.0, 110.0])
    path = np.array([b, a, c, a, b, b])
    direct = outage_many(SC, path, sbs, method="quadrature", rtol=HOVER_RTOL).max
    assert len(set(direct[:3].tolist())) == 3  # three different values, so a mix-up would show
    np.testing.assert_array_equal(outage_along(SC, path, sbs, "exact3d"), direct)
