"""The core's motion of N UAVs (``rust/motion.rs``) is ``thzcore.actuation.actuate`` bit for
bit, row by row: free flight, the speed limit, the wall-braking projection and, from states
that cannot brake in time (reachable only by calling the step directly), the boundary stops."""

import numpy as np
import pytest

import thzcore
from thzcore import _core
from thzcore.actuation import actuate
from thzcore.batched_motion import DOT_ROUNDING, core_moves, move_many

SC = thzcore.Scenario()

needs_rounding = pytest.mark.skipif(DOT_ROUNDING is None, reason="numpy's dot rounding here is neither of the core's")


def random_states(n: int, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Positions anywhere in the box, a third of them within 2 m of a face or corner;
    velocities up to v_max in any direction (many toward a near face); actions in the cube,
    some at its corners."""
    rng = np.random.default_rng(seed)
    low, high = np.array([0.0, 0.0, SC.h_min]), np.array([SC.area_m, SC.area_m, SC.h_max])
    pos = rng.uniform(low, high, (n, 3))
    near = rng.random(n) < 0.35
    faces = np.where(rng.random((n, 3)) < 0.5, low + rng.uniform(0, 2.0, (n, 3)), high - rng.uniform(0, 2.0, (n, 3)))
    pick = rng.random((n, 3)) < 0.6
    pos[near] = np.where(pick[near], faces[near], pos[near])
    vel = rng.standard_normal((n, 3))
    vel *= (rng.uniform(0, 1.0, (n, 1)) * SC.v_max) / np.linalg.norm(vel, axis=1, keepdims=True)
    vel[rng.random(n) < 0.2] = 0.0
    act = rng.uniform(-1, 1, (n, 3))
    corner = rng.random(n) < 0.1
    act[corner] = np.sign(act[corner])  # cube corners: |a| = sqrt(3), scaled into the ball
    return pos, vel, act


@needs_rounding
@pytest.mark.parametrize("mode", ["acceleration", "velocity"])
def test_the_core_step_is_actuate_bit_for_bit(mode):
    pos, vel, act = random_states(4000, 1 if mode == "acceleration" else 2)
    got = move_many(SC, mode, pos, vel, act)
    braked = stopped = 0
    for i in range(len(pos)):
        m = actuate(SC, mode, pos[i], vel[i], act[i])
        want = (m.position, m.velocity, m.acceleration, m.max_accel, m.stopped, m.braked)
        for name, g, w in zip(
            ("position", "velocity", "acceleration", "max_accel", "stopped", "braked"), got, want, strict=True
        ):
            assert np.asarray(g[i]).tobytes() == np.asarray(w, dtype=np.asarray(g[i]).dtype).tobytes(), (
                i,
                name,
                g[i],
                w,
            )
        braked += bool(m.braked.any())
        stopped += bool(m.stopped.any())
    # the sample reaches the projection and the boundary rules, not only free flight
    assert braked > 100 and stopped > 20, (braked, stopped)


@needs_rounding
def test_the_other_dot_rounding_would_give_other_bits():
    """The rounding the probe picked matters: the other one moves some UAV differently (so
    the comparison above could fail, and the probe is what makes it pass)."""
    pos, vel, act = random_states(4000, 3)
    other = "fused" if DOT_ROUNDING == "plain" else "plain"
    mine = _core.motion_steps(SC.core, "velocity", pos, vel, act, DOT_ROUNDING)
    theirs = _core.motion_steps(SC.core, "velocity", pos, vel, act, other)
    assert any(not np.array_equal(a, b) for a, b in zip(mine, theirs, strict=True))
    assert core_moves("acceleration") and not core_moves("waypoint")


@pytest.mark.parametrize(
    "args, match",
    [
        (("sideways", np.zeros((1, 3)), np.zeros((1, 3)), np.zeros((1, 3)), "plain"), "command"),
        (("velocity", np.zeros((1, 3)), np.zeros((1, 3)), np.zeros((1, 3)), "exact"), "rounding"),
        (("velocity", np.zeros((2, 3)), np.zeros((1, 3)), np.zeros((2, 3)), "plain"), "velocities"),
        (("velocity", np.zeros((1, 2)), np.zeros((1, 3)), np.zeros((1, 3)), "plain"), "positions"),
        (("velocity", np.zeros((1, 3)), np.zeros((1, 3)), np.full((1, 3), 1.5), "plain"), "actions"),
        (("velocity", np.full((1, 3), np.nan), np.zeros((1, 3)), np.zeros((1, 3)), "plain"), "positions"),
    ],
)
def test_bad_motion_input_raises_value_error_naming_the_field(args, match):
    with pytest.raises(ValueError, match=match):
        _core.motion_steps(SC.core, *args)
