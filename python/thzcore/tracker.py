"""Flying a waypoint path under the kinematic limits (docs/model.md#motion).

The policy of the paper variant outputs displacements; consecutive ones need not
respect the acceleration limit (from rest the UAV cannot move 10 m in the first
second). So the greedy trajectory is flown as a path: a tracker steers along the
polyline of waypoints with the largest speed from which it can still brake to rest
in the path length left (a discrete-time braking law), so it stops at the end point. Every
control step goes through the env's point-mass model, so ``|a| <= a_max``,
``|v| <= v_max`` hold and the box is never left, by construction.
"""

from __future__ import annotations

import dataclasses
import functools
import math

import numpy as np

from . import kinematics
from .scenario import Scenario

SUBSTEPS = 10
"""Tracker steps per control step ``dt``: finer steps let the tracker brake smoothly."""
BRAKING_MARGIN = 0.9
"""Fraction of a_max the tracker plans its braking with, so rounding never overshoots."""


def _norm3(v: np.ndarray) -> float:
    """|v| of a 3-vector (math.hypot: 5x faster than np.linalg.norm at this size)."""
    return math.hypot(float(v[0]), float(v[1]), float(v[2]))


@functools.lru_cache(maxsize=32)
def substep_scenario(scenario: Scenario) -> Scenario:
    """``scenario`` with the tracker's sub-step ``dt / SUBSTEPS`` (cached: building a
    Scenario validates it in the core)."""
    return scenario.replace(dt=scenario.dt / SUBSTEPS)


@dataclasses.dataclass(frozen=True)
class Flight:
    """A flown trajectory, sampled every ``dt / SUBSTEPS`` s."""

    times: np.ndarray
    """(K,) s from the start."""
    positions: np.ndarray
    """(K, 3) m."""
    velocities: np.ndarray
    """(K, 3) m/s."""
    duration_s: float
    """T_ep: time from the start until the UAV is at rest at the end point."""

    @property
    def end(self) -> np.ndarray:
        return np.asarray(self.positions[-1])

    @property
    def path_length_m(self) -> float:
        return float(np.sum(np.linalg.norm(np.diff(self.positions, axis=0), axis=1)))

    def sampled(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """(times, positions) every ``dt`` seconds (the last sample is the end point)."""
        every = max(1, int(round(dt / (self.times[1] - self.times[0])))) if len(self.times) > 1 else 1
        idx = np.arange(0, len(self.times), every)
        if idx[-1] != len(self.times) - 1:
            idx = np.append(idx, len(self.times) - 1)
        return self.times[idx], self.positions[idx]


def braking_accel(
    scenario: Scenario,
    velocity: np.ndarray,
    to_target: np.ndarray,
    remaining_m: float,
    last: bool,
    h: float,
    a_plan: float,
) -> np.ndarray:
    """The tracker's command for one sub-step of ``h`` s: head for the target (offset
    ``to_target``) at the largest speed from which the UAV can still brake to rest in
    the ``remaining_m`` m of path left, never past the end point within one sub-step
    when the target is the ``last`` one; ``|a| <= a_max``."""
    dist = _norm3(to_target)
    # Largest speed v' after this step from which the UAV can still brake to rest in
    # the path left *after* the step: v'^2 = 2 a (s - (v + v') h / 2).
    v_now = _norm3(velocity)
    reach = max(0.0, remaining_m - 0.5 * v_now * h)
    speed = 0.5 * (-a_plan * h + math.sqrt((a_plan * h) ** 2 + 8.0 * a_plan * reach))
    speed = min(scenario.v_max, speed)
    direction = to_target / dist if dist > 0 else np.zeros(3)
    if last:
        # Never plan to move past the end point within one tracker step.
        speed = min(speed, dist / h)
    return kinematics.clip_norm((speed * direction - velocity) / h, scenario.a_max)


@dataclasses.dataclass(frozen=True)
class TrackStep:
    """One control step of flying toward a target point (``SUBSTEPS`` tracker sub-steps)."""

    position: np.ndarray
    """(3,) m at the end of the step."""
    velocity: np.ndarray
    """(3,) m/s at the end of the step."""
    positions: np.ndarray
    """(SUBSTEPS, 3) m after each sub-step (the last row is ``position``)."""
    velocities: np.ndarray
    """(SUBSTEPS, 3) m/s after each sub-step."""
    stopped: np.ndarray
    """(3,) bool: axes a boundary stopped in some sub-step."""
    max_accel: float
    """Largest acceleration applied in the step, m/s^2 (<= a_max)."""
    braked: np.ndarray
    """(3,) bool: axes on which the wall-braking constraint changed the command in some sub-step."""


def track_step(scenario: Scenario, position: np.ndarray, velocity: np.ndarray, target: np.ndarray) -> TrackStep:
    """Flies one control step ``dt`` from ``(position, velocity)`` toward ``target`` with
    the tracker's braking law, so that held long enough the UAV comes to rest at the
    target; works from any state (a moving UAV turns toward a new target within the
    acceleration limit). Every sub-step is the point-mass model
    (:func:`thzcore.kinematics.accel_step` at ``dt / SUBSTEPS``)."""
    sub = substep_scenario(scenario)
    h = sub.dt
    a_plan = BRAKING_MARGIN * scenario.a_max
    pos = np.asarray(position, dtype=np.float64).copy()
    vel = np.asarray(velocity, dtype=np.float64).copy()
    goal = np.asarray(target, dtype=np.float64)
    positions, velocities = np.empty((SUBSTEPS, 3)), np.empty((SUBSTEPS, 3))
    stopped = np.zeros(3, dtype=bool)
    braked = np.zeros(3, dtype=bool)
    max_accel = 0.0
    for k in range(SUBSTEPS):
        to_target = goal - pos
        accel = braking_accel(scenario, vel, to_target, _norm3(to_target), True, h, a_plan)
        step = kinematics.accel_step(sub, pos, vel, accel)
        max_accel = max(max_accel, _norm3(step.acceleration))
        pos, vel = step.position, step.velocity
        stopped |= step.stopped
        braked |= step.braked
        positions[k], velocities[k] = pos, vel
    return TrackStep(pos.copy(), vel.copy(), positions, velocities, stopped, max_accel, braked)


def fly_path(scenario: Scenario, waypoints: np.ndarray, tolerance_m: float = 0.05) -> Flight:
    """Flies from rest at ``waypoints[0]`` through the others to rest at ``waypoints[-1]``."""
    pts = np.asarray(waypoints, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) < 1:
        raise ValueError(f"waypoints must have shape (K, 3) with K >= 1, got {pts.shape}")
    # Drop repeated points: they would stall the tracker on a zero-length segment.
    keep = [0] + [k for k in range(1, len(pts)) if np.linalg.norm(pts[k] - pts[k - 1]) > 1e-9]
    pts = pts[keep]
    sub = scenario.replace(dt=scenario.dt / SUBSTEPS)
    h = sub.dt
    a_plan = BRAKING_MARGIN * scenario.a_max
    seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    tail = np.concatenate([np.cumsum(seg[::-1])[::-1], [0.0]])  # path length after waypoint k

    pos, vel = pts[0].copy(), np.zeros(3)
    times, positions, velocities = [0.0], [pos.copy()], [vel.copy()]
    target = min(1, len(pts) - 1)
    total = float(seg.sum())
    budget = 20.0 * (total / scenario.v_max + 2.0 * scenario.v_max / scenario.a_max) + 10.0 * scenario.dt
    t = 0.0
    while True:
        to_target = pts[target] - pos
        dist = float(np.linalg.norm(to_target))
        last = target == len(pts) - 1
        if not last and dist < max(0.5, float(np.linalg.norm(vel)) * h):
            target += 1
            continue
        if last and dist < tolerance_m and float(np.linalg.norm(vel)) < tolerance_m:
            break
        accel = braking_accel(scenario, vel, to_target, dist + tail[target], last, h, a_plan)
        step = kinematics.accel_step(sub, pos, vel, accel)
        pos, vel = step.position, step.velocity
        t += h
        times.append(t)
        positions.append(pos.copy())
        velocities.append(vel.copy())
        if t > budget:
            raise RuntimeError(f"tracker did not reach the end point within {budget:.0f} s")
    return Flight(np.array(times), np.array(positions), np.array(velocities), duration_s=t)
