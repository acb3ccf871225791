"""UAV motion (docs/model.md#motion): the point-mass model of the full variant and the
bounded-displacement model of the paper variant.

Pure numpy on (3,) float64 arrays; no randomness. Units: m, m/s, m/s^2, s.

**Point-mass model (full variant): the UAV can always brake inside the box.** The
flight box is ``[0, W]^2 x [h_min, h_max]``. Each axis keeps a braking reserve: the
commanded acceleration is projected onto the accelerations after which the UAV can
still stop before every face of the box, braking on each axis at no more than
``b = a_max / sqrt(3)`` (so that braking on all three axes at once, in a corner of the
box, stays within ``|a| <= a_max``). With constant acceleration over each step ``dt``,
braking from a speed ``u`` toward a face (``-b`` per step while ``u >= b dt``, then
``-u / dt`` for the last step) covers

    ``sigma(u) = n^2 b dt^2 / 2 + (n + 1/2) dt r``, ``u = n b dt + r``, ``0 <= r < b dt``,

the discrete counterpart of ``u^2 / (2 b)`` (it tends to it as ``dt -> 0``). A state
is *safe* when ``sigma(u) <= d`` for the distance ``d`` to the face ahead on every
axis. From a safe state the admissible accelerations of an axis form an interval
(those after which the path of the step stays in the box and the end state is safe);
it always holds the braking action and ``-v / dt`` (stopping in one step), so the
projection below never fails and the next state is safe again. The UAV starts at rest
(safe), so every state of an episode is safe and

* ``|a| <= a_max`` and ``|v| <= v_max`` on every step, walls and altitude bounds
  included: no step is stopped by a boundary, so the altitude rule never acts in this model;
* at full thrust toward a face the UAV brakes in time and comes to rest at it (it
  closes the last centimetres geometrically: each step may only cover the distance it
  can also stop in).

The applied acceleration is computed in two projections: the command onto the ball
``|a| <= a_max`` intersected with the box of the per-axis intervals (the Euclidean
projection, by bisection on its one multiplier; the command itself whenever it is
admissible, i.e. everywhere away from the faces), then the speed limit (the new
velocity projected onto the ball ``|v| <= v_max``, which keeps the acceleration on the
segment between the first projection and ``-v / dt``, both admissible).
``MotionStep.braked`` says which axes the braking constraint changed.

A state that is not safe is reachable only by calling :func:`accel_step` directly (or
by changing ``dt`` in flight): its axes brake as hard as the reserve allows and the
boundary rules below catch the rest (``MotionStep.stopped``).

**Boundary rules (the paper model, and the fallback above).**

* **Altitude.** A move whose new altitude would leave ``[h_min, h_max]``
  keeps the old altitude, and the vertical speed becomes 0.
* **x, y.** A move whose new x (or y) would leave ``[0, area_m]`` is stopped at the
  edge: that coordinate is clamped to the edge and that velocity component becomes 0.
  Clamping, rather than keeping the old coordinate as the altitude rule does,
  lets the UAV reach hover points on the edge of the area.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from .scenario import Scenario

BRAKING_SHARE = 1.0 / math.sqrt(3.0)
"""The per-axis braking reserve as a share of ``a_max``: three axes braking at once stay within ``a_max``."""
ROUNDING_M = 1e-9
"""A position this close outside a face (floating-point rounding of a safe step) is put on the face."""
_BISECTION_STEPS = 60


@dataclasses.dataclass(frozen=True)
class MotionStep:
    """Result of one control step."""

    position: np.ndarray
    """New position (3,), m."""
    velocity: np.ndarray
    """New velocity (3,), m/s (zeros in the paper model, which has no velocity state)."""
    acceleration: np.ndarray
    """Acceleration actually applied (3,), m/s^2: the command after the braking constraint
    and the speed limit (before a boundary stop, which only the paper model and unsafe
    states see)."""
    stopped: np.ndarray
    """(3,) bool: axes on which a boundary stopped the move (x, y clamped; z kept)."""
    braked: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(3, dtype=bool))
    """(3,) bool: axes on which the braking constraint changed the commanded acceleration."""


def clip_norm(vec: np.ndarray, limit: float) -> np.ndarray:
    """``vec`` scaled down to norm ``limit`` if longer (direction kept)."""
    norm = float(np.linalg.norm(vec))
    if norm > limit:
        return vec * (limit / norm)
    return vec.copy()


def braking_distance(u: float, b: float, dt: float) -> float:
    """``sigma(u)``: distance covered while braking from speed ``u >= 0`` to rest at
    ``b`` per step of ``dt`` (the last step stops exactly; see the module docs)."""
    n = math.floor(u / (b * dt))
    r = u - n * b * dt
    return n * n * b * dt * dt / 2.0 + (n + 0.5) * dt * r


def _toward_limit(d: float, u: float, b: float, dt: float) -> float | None:
    """Largest acceleration toward a face at distance ``d`` (velocity ``u`` toward it)
    after which the path stays in front of the face and the end state can still brake:
    ``(w - u) / dt`` for the largest end velocity ``w >= 0`` with
    ``(u + w) dt / 2 + sigma(w) <= d``. None when even stopping in one step (w = 0)
    would cross the face: the state is not safe."""
    slack = d - u * dt / 2.0
    if slack < -ROUNDING_M:
        return None
    # (u + w) dt / 2 + sigma(w) = u dt / 2 + b dt^2 n (n + 1) / 2 + (n + 1) dt r for w = n b dt + r
    q = max(slack, 0.0) * 2.0 / (b * dt * dt)
    n = math.floor((math.sqrt(1.0 + 4.0 * q) - 1.0) / 2.0)
    while n > 0 and n * (n + 1) > q:  # rounding of the square root
        n -= 1
    while (n + 1) * (n + 2) <= q:
        n += 1
    r = (max(slack, 0.0) - b * dt * dt * n * (n + 1) / 2.0) / ((n + 1) * dt)
    w = n * b * dt + min(max(r, 0.0), b * dt)
    return (w - u) / dt


def admissible_box(
    scenario: Scenario, position: np.ndarray, velocity: np.ndarray
) -> tuple[np.ndarray, np.ndarray, bool]:
    """Per-axis bounds ``(low, high)`` on the acceleration that keep the next state safe
    (see the module docs; infinite on an axis far from both faces), and whether the
    current state is safe."""
    found = _bounds(scenario, position, velocity)
    if found is None:
        return np.full(3, -np.inf), np.full(3, np.inf), True
    return found


def _bounds(
    scenario: Scenario, position: np.ndarray, velocity: np.ndarray
) -> tuple[np.ndarray, np.ndarray, bool] | None:
    """:func:`admissible_box`, or None when no command of norm ``a_max`` can bind (the
    common case, kept cheap: the env takes this step every time)."""
    sc, dt = scenario, scenario.dt
    b = BRAKING_SHARE * sc.a_max
    faces = ((0.0, sc.area_m), (0.0, sc.area_m), (sc.h_min, sc.h_max))
    low: np.ndarray | None = None
    high: np.ndarray | None = None
    safe = True
    for i, (lo, hi) in enumerate(faces):
        p, v = float(position[i]), float(velocity[i])
        # Far from both faces no command of norm a_max can bind: the step covers at most
        # (2|v| + a_max dt) dt / 2 and sigma(w) <= w^2 / (2 b) + b dt^2 / 8.
        w = abs(v) + sc.a_max * dt
        reach = (abs(v) + 0.5 * w) * dt + w * w / (2.0 * b) + b * dt * dt / 8.0
        if min(hi - p, p - lo) > reach:
            continue
        if low is None or high is None:
            low, high = np.full(3, -np.inf), np.full(3, np.inf)
        up = _toward_limit(hi - p, v, b, dt)
        down = _toward_limit(p - lo, -v, b, dt)
        if up is None or down is None or -down > up:
            safe = False
            # brake as hard as the reserve allows toward rest on this axis
            low[i] = high[i] = min(max(-v / dt, -b), b)
            continue
        low[i], high[i] = -down, up
    if low is None or high is None:
        return None
    return low, high, safe


def _project_ball_box(a: np.ndarray, radius: float, low: np.ndarray, high: np.ndarray) -> np.ndarray:
    """Euclidean projection of ``a`` onto ``{|x| <= radius} x [low, high]``: ``clip(t a)``
    for the largest ``t`` in [0, 1] whose norm is within the radius (the norm of ``clip(t a)``
    does not grow as ``t`` shrinks). The box must meet the ball (``|clip(0)| <= radius``)."""
    full: np.ndarray = np.clip(a, low, high)
    if float(np.linalg.norm(full)) <= radius:
        return full
    t_in, t_out = 0.0, 1.0
    for _ in range(_BISECTION_STEPS):
        t = 0.5 * (t_in + t_out)
        if float(np.linalg.norm(np.clip(t * a, low, high))) <= radius:
            t_in = t
        else:
            t_out = t
    inside: np.ndarray = np.clip(t_in * a, low, high)
    return inside


def _apply_bounds(
    scenario: Scenario, old: np.ndarray, new: np.ndarray, vel: np.ndarray, rounding: float = 0.0
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The boundary rules of the module docstring, applied to a tentative move; a position
    at most ``rounding`` outside a face is put on the face and is not a stop."""
    new = new.copy()
    vel = vel.copy()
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
            new[2] = old[2]  # keep the old altitude (docs/model.md#motion)
            vel[2] = 0.0
            stopped[2] = True
        else:
            new[2] = min(max(new[2], scenario.h_min), scenario.h_max)
    return new, vel, stopped


def accel_step(scenario: Scenario, position: np.ndarray, velocity: np.ndarray, accel: np.ndarray) -> MotionStep:
    """One step of the point-mass model (docs/model.md#motion) under a constant commanded acceleration.

    ``accel`` must already satisfy ``|accel| <= a_max`` (the env scales its action so).
    The command is projected onto the accelerations that keep a braking reserve before
    every face of the box (module docs), then the speed limit applies: if
    ``|v + a dt| > v_max`` the new velocity is projected onto the speed ball,
    ``v_c = v' v_max / |v'|``, and the acceleration becomes ``a_e = (v_c - v) / dt``; the
    displacement is the one of that constant acceleration, ``(v + v_c) dt / 2``, so
    position and velocity stay consistent. Both projections are non-expansive toward
    admissible points, so ``|a_e| <= |a| <= a_max`` and the speed stays ``<= v_max``
    throughout the step. From a safe state nothing leaves the box; otherwise the
    boundary rules apply.
    """
    dt = scenario.dt
    bounds = _bounds(scenario, position, velocity)
    if bounds is None:  # away from every face: the command as given
        a, safe, braked = accel, True, np.zeros(3, dtype=bool)
    else:
        low, high, safe = bounds
        accel = np.asarray(accel, dtype=np.float64)
        braked = (accel < low) | (accel > high)
        a = _project_ball_box(accel, scenario.a_max, low, high) if braked.any() else accel
    v_new = clip_norm(velocity + a * dt, scenario.v_max)
    a_eff = (v_new - velocity) / dt
    tentative = position + velocity * dt + 0.5 * a_eff * dt * dt
    pos, vel, stopped = _apply_bounds(scenario, position, tentative, v_new, ROUNDING_M if safe else 0.0)
    return MotionStep(position=pos, velocity=vel, acceleration=a_eff, stopped=stopped, braked=braked)


def displacement_step(scenario: Scenario, position: np.ndarray, displacement: np.ndarray) -> MotionStep:
    """One step of the paper's model: ``p' = p + d`` with ``|d| <= max_step_m`` (the env
    scales its action so), then the boundary rules of the module docstring."""
    tentative = position + displacement
    pos, _vel, stopped = _apply_bounds(scenario, position, tentative, np.zeros(3))
    return MotionStep(position=pos, velocity=np.zeros(3), acceleration=np.zeros(3), stopped=stopped)


def in_flight_box(scenario: Scenario, position: np.ndarray) -> bool:
    """Whether ``position`` lies in ``[0, W]^2 x [h_min, h_max]``."""
    x, y, z = (float(c) for c in position)
    w = scenario.area_m
    return 0.0 <= x <= w and 0.0 <= y <= w and scenario.h_min <= z <= scenario.h_max
