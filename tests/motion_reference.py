"""The point-mass step on numpy (3,) arrays, as ``thzcore.kinematics`` computed it before its
hot path moved to plain floats: the second implementation the float path must match bit for
bit (``tests/test_motion_floats.py``). Only the per-face limit (``_toward_limit``, scalar in
both) is shared."""

import numpy as np

from thzcore.kinematics import _BISECTION_STEPS, BRAKING_SHARE, ROUNDING_M, _toward_limit


def clip_norm(vec, limit):
    norm = float(np.linalg.norm(vec))
    if norm > limit:
        return vec * (limit / norm)
    return vec.copy()


def bounds(scenario, position, velocity):
    sc, dt = scenario, scenario.dt
    b = BRAKING_SHARE * sc.a_max
    faces = ((0.0, sc.area_m), (0.0, sc.area_m), (sc.h_min, sc.h_max))
    low = high = None
    safe = True
    for i, (lo, hi) in enumerate(faces):
        p, v = float(position[i]), float(velocity[i])
        w = abs(v) + sc.a_max * dt
        reach = (abs(v) + 0.5 * w) * dt + w * w / (2.0 * b) + b * dt * dt / 8.0
        if min(hi - p, p - lo) > reach:
            continue
        if low is None:
            low, high = np.full(3, -np.inf), np.full(3, np.inf)
        up = _toward_limit(hi - p, v, b, dt)
        down = _toward_limit(p - lo, -v, b, dt)
        if up is None or down is None or -down > up:
            safe = False
            low[i] = high[i] = min(max(-v / dt, -b), b)
            continue
        low[i], high[i] = -down, up
    if low is None:
        return None
    return low, high, safe


def project_ball_box(a, radius, low, high):
    full = np.clip(a, low, high)
    if float(np.linalg.norm(full)) <= radius:
        return full
    t_in, t_out = 0.0, 1.0
    for _ in range(_BISECTION_STEPS):
        t = 0.5 * (t_in + t_out)
        if float(np.linalg.norm(np.clip(t * a, low, high))) <= radius:
            t_in = t
        else:
            t_out = t
    return np.clip(t_in * a, low, high)


def apply_bounds(scenario, old, new, vel, rounding=0.0):
    new, vel = new.copy(), vel.copy()
    stopped = np.zeros(3, dtype=bool)
    for axis in (0, 1):
        if new[axis] < 0.0 or new[axis] > scenario.area_m:
            outside = max(-new[axis], new[axis] - scenario.area_m)
            new[axis] = min(max(new[axis], 0.0), scenario.area_m)
            if outside > rounding:
                vel[axis] = 0.0
                stopped[axis] = True
    if new[2] < scenario.h_min or new[2] > scenario.h_max:
        outside = max(scenario.h_min - new[2], new[2] - scenario.h_max)
        if outside > rounding:
            new[2] = old[2]
            vel[2] = 0.0
            stopped[2] = True
        else:
            new[2] = min(max(new[2], scenario.h_min), scenario.h_max)
    return new, vel, stopped


def accel_step(scenario, position, velocity, accel):
    """(position, velocity, acceleration, stopped, braked), arrays."""
    dt = scenario.dt
    found = bounds(scenario, position, velocity)
    if found is None:
        a, safe, braked = accel, True, np.zeros(3, dtype=bool)
    else:
        low, high, safe = found
        braked = (accel < low) | (accel > high)
        a = project_ball_box(accel, scenario.a_max, low, high) if braked.any() else accel
    v_new = clip_norm(velocity + a * dt, scenario.v_max)
    a_eff = (v_new - velocity) / dt
    tentative = position + velocity * dt + 0.5 * a_eff * dt * dt
    pos, vel, stopped = apply_bounds(scenario, position, tentative, v_new, ROUNDING_M if safe else 0.0)
    return pos, vel, a_eff, stopped, braked


def command(scenario, mode, velocity, action):
    """The commanded acceleration of ``"acceleration"`` and ``"velocity"`` actions."""
    unit = action / max(1.0, float(np.linalg.norm(action)))
    if mode == "acceleration":
        return scenario.a_max * unit
    return clip_norm((scenario.v_max * unit - velocity) / scenario.dt, scenario.a_max)


def check_action(action):
    return np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
