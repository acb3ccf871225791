"""UAV motion (docs/model.md#motion): the point-mass model of the full variant and the
bounded-displacement model of the paper variant, both with the altitude rule.

Pure numpy on (3,) float64 arrays; no randomness. Units: m, m/s, m/s^2, s.

Boundary handling, the same in both models:

* **Altitude.** A move whose new altitude would leave ``[h_min, h_max]``
  keeps the old altitude, and the vertical speed becomes 0.
* **x, y.** A move whose new x (or y) would leave ``[0, area_m]`` is stopped at the
  edge: that coordinate is clamped to the edge and that velocity component becomes
  0 (the UAV "touches the fence and stops" along that axis; the other axes move on).
  Clamping, rather than keeping the old coordinate as the altitude rule does,
  lets the UAV reach hover points on the edge of the area.

These stops are imposed by the boundary, not commanded, so on a step where one
happens the velocity change along the stopped axis can exceed ``a_max dt``; on
every other axis, and on every step without a stop, ``|v_new - v| <= a_max dt``.
``MotionStep.stopped`` says which axes were stopped.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from .scenario import Scenario


@dataclasses.dataclass(frozen=True)
class MotionStep:
    """Result of one control step."""

    position: np.ndarray
    """New position (3,), m."""
    velocity: np.ndarray
    """New velocity (3,), m/s (zeros in the paper model, which has no velocity state)."""
    acceleration: np.ndarray
    """Acceleration actually applied before any boundary stop (3,), m/s^2:
    the command, reduced where the speed limit binds."""
    stopped: np.ndarray
    """(3,) bool: axes on which a boundary stopped the move (x, y clamped; z kept)."""


def clip_norm(vec: np.ndarray, limit: float) -> np.ndarray:
    """``vec`` scaled down to norm ``limit`` if longer (direction kept)."""
    norm = float(np.linalg.norm(vec))
    if norm > limit:
        return vec * (limit / norm)
    return vec.copy()


def _apply_bounds(
    scenario: Scenario, old: np.ndarray, new: np.ndarray, vel: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The boundary rules of the module docstring, applied to a tentative move."""
    new = new.copy()
    vel = vel.copy()
    stopped = np.zeros(3, dtype=bool)
    for axis in (0, 1):
        if new[axis] < 0.0 or new[axis] > scenario.area_m:
            new[axis] = min(max(new[axis], 0.0), scenario.area_m)
            vel[axis] = 0.0
            stopped[axis] = True
    if new[2] < scenario.h_min or new[2] > scenario.h_max:
        new[2] = old[2]  # keep the old altitude (docs/model.md#motion)
        vel[2] = 0.0
        stopped[2] = True
    return new, vel, stopped


def accel_step(scenario: Scenario, position: np.ndarray, velocity: np.ndarray, accel: np.ndarray) -> MotionStep:
    """One step of the point-mass model (docs/model.md#motion) under a constant commanded acceleration.

    ``accel`` must already satisfy ``|accel| <= a_max`` (the env scales its action so).
    Nominal motion: ``v' = v + a dt``. If ``|v'| > v_max`` the new velocity is
    projected onto the speed ball, ``v_c = v' v_max / |v'|``, and the acceleration
    actually applied becomes ``a_e = (v_c - v) / dt``; the displacement is the one of
    that constant acceleration, ``v dt + a_e dt^2 / 2 = (v + v_c) dt / 2``, so position
    and velocity stay consistent. Because the projection onto a ball is non-expansive
    and ``|v| <= v_max``, ``|a_e| <= |a| <= a_max`` and the speed stays ``<= v_max``
    throughout the step (it moves on a straight line between two points of the ball).
    Then the boundary rules of the module docstring apply.
    """
    dt = scenario.dt
    v_new = clip_norm(velocity + accel * dt, scenario.v_max)
    a_eff = (v_new - velocity) / dt
    tentative = position + velocity * dt + 0.5 * a_eff * dt * dt
    pos, vel, stopped = _apply_bounds(scenario, position, tentative, v_new)
    return MotionStep(position=pos, velocity=vel, acceleration=a_eff, stopped=stopped)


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
