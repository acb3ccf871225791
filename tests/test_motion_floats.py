"""The env's motion on plain floats is the numpy-array computation bit for bit
(``tests/motion_reference.py``): free flight, the speed limit, the wall-braking projection
at every face and corner, unsafe states, signed zeros, both command modes."""

import numpy as np
import pytest

import motion_reference as ref
import thzcore
from thzcore import kinematics
from thzcore.actuation import actuate

SC = thzcore.Scenario()


def _states(rng, n):
    """Positions spread over the box with many on or next to a face (and exact zeros in
    the velocity), velocities up to beyond v_max, commands inside the unit cube."""
    w, lo, hi = SC.area_m, SC.h_min, SC.h_max
    for _ in range(n):
        p = np.array([rng.uniform(0, w), rng.uniform(0, w), rng.uniform(lo, hi)])
        for i, (a, b) in enumerate(((0.0, w), (0.0, w), (lo, hi))):
            r = rng.random()
            if r < 0.2:
                p[i] = a + rng.choice([0.0, 1e-12, rng.uniform(0, 2)])
            elif r < 0.4:
                p[i] = b - rng.choice([0.0, 1e-12, rng.uniform(0, 2)])
        v = rng.normal(0, SC.v_max / 2, 3) * rng.choice([0.0, 0.1, 1.0, 1.5])
        v[rng.random(3) < 0.2] = rng.choice([0.0, -0.0])
        a = rng.uniform(-1, 1, 3) * rng.choice([0.2, 1.0, 1.0, 2.0])
        a[rng.random(3) < 0.15] = rng.choice([0.0, -0.0, 1.0, -1.0])
        yield p, v, np.clip(a, -1.0, 1.0)


def _same(a, b):
    return np.asarray(a).tobytes() == np.asarray(b).tobytes()


def test_accel_step_on_floats_is_the_array_step_bit_for_bit():
    rng = np.random.default_rng(7)
    braked = unsafe = 0
    for p, v, a in _states(rng, 4000):
        accel = SC.a_max * a / max(1.0, float(np.linalg.norm(a)))
        want = ref.accel_step(SC, p, v, accel)
        got = kinematics.accel_step(SC, p, v, accel)
        for name, x, y in zip(
            ("position", "velocity", "acceleration", "stopped", "braked"),
            want,
            (got.position, got.velocity, got.acceleration, got.stopped, got.braked),
            strict=True,
        ):
            assert _same(x, y), (name, p, v, a, x, y)
        braked += bool(want[4].any())
        found = ref.bounds(SC, p, v)
        unsafe += found is not None and not found[2]
    # the cases that exercise the projection and the fallback are there
    assert braked > 300 and unsafe > 20


@pytest.mark.parametrize("mode", ["acceleration", "velocity"])
def test_actuate_on_floats_is_the_array_step_bit_for_bit(mode):
    rng = np.random.default_rng(11)
    for p, v, a in _states(rng, 2000):
        action = ref.check_action(a)
        accel = ref.command(SC, mode, v, action)
        want = ref.accel_step(SC, p, v, accel)
        got = actuate(SC, mode, p, v, action)
        assert _same(want[0], got.position) and _same(want[1], got.velocity)
        assert _same(want[2], got.acceleration) and _same(want[3], got.stopped) and _same(want[4], got.braked)
        assert got.max_accel == float(np.linalg.norm(want[2]))
        assert _same(got.path, want[0][None, :])


def test_norm3_is_numpys_norm_bit_for_bit():
    rng = np.random.default_rng(3)
    x = rng.normal(size=(20000, 3)) * rng.choice([1e-3, 1.0, 1e3], size=(20000, 1))
    got = np.array([kinematics.norm3(*row) for row in x.tolist()])
    want = np.array([np.linalg.norm(row) for row in x])
    assert got.tobytes() == want.tobytes()
