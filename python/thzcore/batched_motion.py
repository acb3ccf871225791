"""The acceleration and velocity actions of N UAVs in one core call (``rust/motion.rs``),
with the same bits as :func:`thzcore.actuation.actuate` on each of them.

``rust/motion.rs`` transcribes :mod:`thzcore.kinematics` operation for operation. The one
operation of the Python step that belongs to the machine is numpy's dot product of a
3-vector (:func:`thzcore.kinematics.norm3`): the BLAS kernel numpy loads rounds it either as
three products summed or as a chain of fused multiply-adds, depending on the CPU it runs
on. :data:`DOT_ROUNDING` is the one numpy uses here, probed once at import on vectors where
the two differ; ``None`` (numpy matched neither) means the envs keep the Python step.
"""

from __future__ import annotations

from typing import Literal, cast

import numpy as np

from . import _core
from .scenario import Scenario

FAST_MODES = ("acceleration", "velocity")
"""The action modes the core moves (the waypoint mode flies the Python path tracker)."""

_PROBE_VECTORS = 512


def _numpy_dot_rounding() -> str | None:
    """``"plain"`` or ``"fused"``: the rounding of ``v.dot(v)`` numpy gives on this machine
    for the 3-vectors :func:`thzcore.kinematics.norm3` builds, or None if neither matches."""
    rng = np.random.default_rng(20261222)
    values = rng.standard_normal((_PROBE_VECTORS, 3)) * rng.uniform(1e-3, 1e3, (_PROBE_VECTORS, 1))
    dots = []
    for x, y, z in values.tolist():
        v = np.array((x, y, z))  # built as norm3 builds it
        dots.append(v.dot(v))
    numpy_dots = np.array(dots)
    plain = _core.dot3_rows(values, "plain")
    fused = _core.dot3_rows(values, "fused")
    if np.array_equal(plain, fused):  # cannot happen for these vectors: the probe would decide nothing
        raise RuntimeError("the dot-rounding probe has no vector on which the two roundings differ")
    for name, candidate in (("plain", plain), ("fused", fused)):
        if np.array_equal(candidate, numpy_dots):
            return name
    return None


DOT_ROUNDING: str | None = _numpy_dot_rounding()
"""How numpy rounds a 3-vector's dot product here (``"plain"``/``"fused"``), or None."""


def core_moves(mode: str) -> bool:
    """Whether :func:`move_many` gives :func:`thzcore.actuation.actuate`'s bits for ``mode``."""
    return DOT_ROUNDING is not None and mode in FAST_MODES


def move_many(
    scenario: Scenario, mode: str, positions: np.ndarray, velocities: np.ndarray, actions: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """One control step of N UAVs: ``positions``, ``velocities`` (N, 3) float64 m, m/s;
    ``actions`` (N, 3) float64 in [-1, 1] (checked by the caller). Returns the new positions
    and velocities, the applied accelerations (N, 3), the largest acceleration of each step
    (N,), and the stopped and braked axes (N, 3) bool: per row what ``actuate`` returns.
    Only for the modes where :func:`core_moves` is True."""
    if DOT_ROUNDING is None:
        raise RuntimeError("numpy's dot rounding on this machine is not one the core reproduces")
    command = cast(Literal["acceleration", "velocity"], mode)
    rounding = cast(Literal["plain", "fused"], DOT_ROUNDING)
    return _core.motion_steps(scenario.core, command, positions, velocities, actions, rounding)
