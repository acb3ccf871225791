"""How the full variant's action moves the UAV: one control step ``dt`` under the
point-mass model (docs/model.md#uav-motion), for each of the three action modes.

Pure numpy, shared by :class:`thzcore.envs.UavThzEnv` and :func:`thzcore.pilot.fly`,
so a pilot flies outside the env exactly as it was trained.

* ``"acceleration"``: ``a`` in [-1, 1]^3 commands ``a_max a / max(1, |a|)`` m/s^2 for
  the whole step (:func:`thzcore.kinematics.accel_step`).
* ``"velocity"``: ``a`` commands the velocity ``v_max a / max(1, |a|)``; the step applies
  the acceleration that reaches it, limited to ``a_max`` (one constant-acceleration step).
* ``"waypoint"``: ``a`` is a point of the flight box in normalised coordinates
  (:func:`thzcore.observation.position_from_normalised`: ``-1`` and ``1`` are the box
  faces); the path tracker flies toward it for one step with its braking law
  (:func:`thzcore.tracker.track_step`, ``SUBSTEPS`` point-mass sub-steps), so a target
  held long enough is reached and the UAV comes to rest there.

In every mode ``|a| <= a_max`` and ``|v| <= v_max`` on every (sub-)step.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from . import kinematics, tracker
from .observation import position_from_normalised
from .scenario import Scenario

ACTION_MODES = ("acceleration", "velocity", "waypoint")


@dataclasses.dataclass(frozen=True)
class Actuation:
    """The UAV's motion over one control step."""

    position: np.ndarray
    """(3,) m at the end of the step."""
    velocity: np.ndarray
    """(3,) m/s at the end of the step."""
    stopped: np.ndarray
    """(3,) bool: axes a boundary stopped during the step."""
    acceleration: np.ndarray
    """(3,) m/s^2 applied before any boundary stop: the constant acceleration of the step
    (``"acceleration"``, ``"velocity"``), or the mean over the sub-steps (``"waypoint"``)."""
    max_accel: float
    """Largest acceleration applied during the step, m/s^2."""
    target: np.ndarray | None
    """(3,) m: the commanded waypoint (``"waypoint"`` mode), else None."""
    path: np.ndarray
    """(K, 3) m: positions within the step, end of step last (K = 1, or SUBSTEPS for waypoints)."""
    braked: np.ndarray
    """(3,) bool: axes on which the wall-braking constraint changed the command (in any sub-step)."""


def unit_ball(action: np.ndarray) -> np.ndarray:
    """The cube [-1, 1]^3 mapped into the unit ball: ``a / max(1, |a|)``."""
    return action / max(1.0, float(np.linalg.norm(action)))


def actuate(scenario: Scenario, mode: str, position: np.ndarray, velocity: np.ndarray, action: np.ndarray) -> Actuation:
    """One control step of ``mode`` from ``(position, velocity)`` under ``action`` in
    [-1, 1]^3 (already checked by the caller)."""
    sc = scenario
    if mode == "waypoint":
        target = position_from_normalised(sc, action)
        step = tracker.track_step(sc, position, velocity, target)
        mean_accel = (step.velocity - np.asarray(velocity, dtype=np.float64)) / sc.dt
        return Actuation(
            step.position, step.velocity, step.stopped, mean_accel, step.max_accel, target, step.positions, step.braked
        )
    # plain floats: the same operations as on (3,) arrays, bit for bit (kinematics.Vec3)
    ax, ay, az = np.asarray(action, dtype=np.float64).tolist()
    scale = max(1.0, kinematics.norm3(ax, ay, az))
    ux, uy, uz = ax / scale, ay / scale, az / scale
    vel = kinematics.as_xyz(velocity)
    if mode == "acceleration":
        accel = (sc.a_max * ux, sc.a_max * uy, sc.a_max * uz)
    elif mode == "velocity":
        v_max, dt = sc.v_max, sc.dt
        accel = kinematics.clip_norm3(
            (v_max * ux - vel[0]) / dt, (v_max * uy - vel[1]) / dt, (v_max * uz - vel[2]) / dt, sc.a_max
        )
    else:
        raise ValueError(f"action mode = {mode!r} is out of range: allowed one of {', '.join(ACTION_MODES)}")
    pos, new_vel, acc, stopped, braked = kinematics.accel_step_xyz(sc, kinematics.as_xyz(position), vel, accel)
    end = np.array(pos)
    return Actuation(
        end,
        np.array(new_vel),
        np.array(stopped),
        np.array(acc),
        kinematics.norm3(*acc),
        None,
        end[None, :].copy(),
        np.array(braked),
    )
