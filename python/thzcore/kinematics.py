"""UAV motion (docs/model.md#motion): the point-mass model of the full variant and the
bounded-displacement model of the paper variant.

(3,) float64 arrays in and out, plain Python floats inside (the same IEEE operations in the
same order, at a fraction of the cost per operation); no randomness. Units: m, m/s, m/s^2, s.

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


def norm3(x: float, y: float, z: float) -> float:
    """``float(np.linalg.norm((x, y, z)))`` bit for bit, for the hot path on plain floats.

    numpy's norm of a vector is the square root of its BLAS dot product, which may fuse the
    multiply-adds (it did with the kernel of the Intel development machine; on the AMD EPYC
    one it is the plain sum), so ``math.sqrt(x * x + y * y + z * z)`` can differ from it in the
    last bit for about one vector in ten; a different last bit would change every trajectory
    after it (:mod:`thzcore.batched_motion` probes which rounding numpy uses). So this takes
    the same dot product, without the wrapper of ``np.linalg.norm`` (a third of its cost)."""
    v = np.array((x, y, z))
    return math.sqrt(v.dot(v))


_DECISIVE = 1e-12
"""Relative margin beyond which ``x*x + y*y + z*z`` in plain floats (at most five roundings)
decides ``|v| <= r`` the same way as the dot product of :func:`norm3` (at most three)."""


def _within(x: float, y: float, z: float, radius: float) -> bool:
    """``norm3(x, y, z) <= radius``, from the plain sum unless it is within the margin."""
    s = x * x + y * y + z * z
    r2 = radius * radius
    if s < r2 * (1.0 - _DECISIVE):
        return True
    if s > r2 * (1.0 + _DECISIVE):
        return False
    return norm3(x, y, z) <= radius


def _clip_array_bound(x: float, low: float, high: float) -> float:
    """``np.clip(x, low, high)`` with array bounds, bit for bit (signed zeros included:
    numpy takes ``low`` unless ``x > low``, then ``high`` unless below it)."""
    m = x if x > low else low
    return m if m < high else high


def clip_norm(vec: np.ndarray, limit: float) -> np.ndarray:
    """``vec`` scaled down to norm ``limit`` if longer (direction kept)."""
    norm = float(np.linalg.norm(vec))
    if norm > limit:
        return vec * (limit / norm)
    return vec.copy()


def clip_norm3(x: float, y: float, z: float, limit: float) -> tuple[float, float, float]:
    """:func:`clip_norm` on plain floats, bit for bit."""
    norm = norm3(x, y, z)
    if norm > limit:
        s = limit / norm
        return x * s, y * s, z * s
    return x, y, z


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
    found = _bounds(scenario, as_xyz(position), as_xyz(velocity))
    if found is None:
        return np.full(3, -np.inf), np.full(3, np.inf), True
    low, high, safe = found
    return np.array(low), np.array(high), safe


Vec3 = tuple[float, float, float]
"""A 3-vector as plain floats: the step's arithmetic on them is numpy's on (3,) arrays
(the same IEEE operations in the same order), at a fraction of the cost per operation."""


def as_xyz(v: np.ndarray) -> Vec3:
    """A (3,) vector as plain floats."""
    x, y, z = np.asarray(v, dtype=np.float64).tolist()
    return x, y, z


def _bounds(scenario: Scenario, position: Vec3, velocity: Vec3) -> tuple[list[float], list[float], bool] | None:
    """:func:`admissible_box` on plain floats, or None when no command of norm ``a_max`` can
    bind (the common case, kept cheap: the env takes this step every time)."""
    sc, dt = scenario, scenario.dt
    a_max = sc.a_max
    b = BRAKING_SHARE * a_max
    faces = ((0.0, sc.area_m), (0.0, sc.area_m), (sc.h_min, sc.h_max))
    low: list[float] | None = None
    high: list[float] | None = None
    safe = True
    for i in range(3):
        lo, hi = faces[i]
        p, v = position[i], velocity[i]
        # Far from both faces no command of norm a_max can bind: the step covers at most
        # (2|v| + a_max dt) dt / 2 and sigma(w) <= w^2 / (2 b) + b dt^2 / 8.
        w = abs(v) + a_max * dt
        reach = (abs(v) + 0.5 * w) * dt + w * w / (2.0 * b) + b * dt * dt / 8.0
        if min(hi - p, p - lo) > reach:
            continue
        if low is None or high is None:
            low, high = [-math.inf] * 3, [math.inf] * 3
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


def _project_ball_box(a: Vec3, radius: float, low: list[float], high: list[float]) -> Vec3:
    """Euclidean projection of ``a`` onto ``{|x| <= radius} x [low, high]``: ``clip(t a)``
    for the largest ``t`` in [0, 1] whose norm is within the radius (the norm of ``clip(t a)``
    does not grow as ``t`` shrinks). The box must meet the ball (``|clip(0)| <= radius``).
    The same bisection as on numpy arrays, bit for bit (:func:`_within`, :func:`_clip_array_bound`)."""
    ax, ay, az = a
    lx, ly, lz = low
    hx, hy, hz = high
    clip = _clip_array_bound
    full = (clip(ax, lx, hx), clip(ay, ly, hy), clip(az, lz, hz))
    if _within(*full, radius):
        return full
    t_in, t_out = 0.0, 1.0
    for _ in range(_BISECTION_STEPS):
        t = 0.5 * (t_in + t_out)
        if _within(clip(t * ax, lx, hx), clip(t * ay, ly, hy), clip(t * az, lz, hz), radius):
            t_in = t
        else:
            t_out = t
    return clip(t_in * ax, lx, hx), clip(t_in * ay, ly, hy), clip(t_in * az, lz, hz)


def _apply_bounds(
    scenario: Scenario, old: Vec3, new: Vec3, vel: Vec3, rounding: float = 0.0
) -> tuple[list[float], list[float], list[bool]]:
    """The boundary rules of the module docstring, applied to a tentative move; a position
    at most ``rounding`` outside a face is put on the face and is not a stop."""
    pos, v = list(new), list(vel)
    stopped = [False, False, False]
    w = scenario.area_m
    for axis in (0, 1):
        c = pos[axis]
        if c < 0.0 or c > w:
            outside = max(-c, c - w)
            pos[axis] = min(max(c, 0.0), w)
            if outside > rounding:
                v[axis] = 0.0
                stopped[axis] = True
    z, h_min, h_max = pos[2], scenario.h_min, scenario.h_max
    if z < h_min or z > h_max:
        outside = max(h_min - z, z - h_max)
        if outside > rounding:
            pos[2] = old[2]  # keep the old altitude (docs/model.md#motion)
            v[2] = 0.0
            stopped[2] = True
        else:
            pos[2] = min(max(z, h_min), h_max)
    return pos, v, stopped


MotionTuple = tuple[list[float], list[float], Vec3, list[bool], list[bool]]
""":func:`accel_step_xyz`'s result: position, velocity, applied acceleration, stopped, braked."""


def accel_step_xyz(scenario: Scenario, position: Vec3, velocity: Vec3, accel: Vec3) -> MotionTuple:
    """:func:`accel_step` on plain floats (the env's and the tracker's inner loop), bit for bit."""
    dt = scenario.dt
    bounds = _bounds(scenario, position, velocity)
    braked = [False, False, False]
    safe = True
    a = accel
    if bounds is not None:
        low, high, safe = bounds
        braked = [accel[i] < low[i] or accel[i] > high[i] for i in range(3)]
        a = _project_ball_box(accel, scenario.a_max, low, high) if any(braked) else accel
    px, py, pz = position
    vx, vy, vz = velocity
    nx, ny, nz = clip_norm3(vx + a[0] * dt, vy + a[1] * dt, vz + a[2] * dt, scenario.v_max)
    ex, ey, ez = (nx - vx) / dt, (ny - vy) / dt, (nz - vz) / dt
    tentative = (
        px + vx * dt + 0.5 * ex * dt * dt,
        py + vy * dt + 0.5 * ey * dt * dt,
        pz + vz * dt + 0.5 * ez * dt * dt,
    )
    pos, vel, stopped = _apply_bounds(scenario, position, tentative, (nx, ny, nz), ROUNDING_M if safe else 0.0)
    return pos, vel, (ex, ey, ez), stopped, braked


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
    pos, vel, acc, stopped, braked = accel_step_xyz(scenario, as_xyz(position), as_xyz(velocity), as_xyz(accel))
    return MotionStep(
        position=np.array(pos),
        velocity=np.array(vel),
        acceleration=np.array(acc),
        stopped=np.array(stopped),
        braked=np.array(braked),
    )


def displacement_step(scenario: Scenario, position: np.ndarray, displacement: np.ndarray) -> MotionStep:
    """One step of the paper's model: ``p' = p + d`` with ``|d| <= max_step_m`` (the env
    scales its action so), then the boundary rules of the module docstring."""
    pos, stopped = displacement_step_xyz(scenario, as_xyz(position), as_xyz(displacement))
    return MotionStep(position=np.array(pos), velocity=np.zeros(3), acceleration=np.zeros(3), stopped=np.array(stopped))


def displacement_step_xyz(scenario: Scenario, position: Vec3, displacement: Vec3) -> tuple[list[float], list[bool]]:
    """:func:`displacement_step` on plain floats (the paper env's step): position and stopped axes."""
    x, y, z = position
    dx, dy, dz = displacement
    pos, _vel, stopped = _apply_bounds(scenario, position, (x + dx, y + dy, z + dz), (0.0, 0.0, 0.0))
    return pos, stopped


def in_flight_box(scenario: Scenario, position: np.ndarray) -> bool:
    """Whether ``position`` lies in ``[0, W]^2 x [h_min, h_max]``."""
    x, y, z = (float(c) for c in position)
    w = scenario.area_m
    return 0.0 <= x <= w and 0.0 <= y <= w and scenario.h_min <= z <= scenario.h_max
