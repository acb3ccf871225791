"""Local refinement of a hover point with the core's deterministic outage.

A pilot's hover point is a zero-shot guess. Where a few more milliseconds are
available once the UAV hovers, a compass search (the oracle's own refinement,
:func:`thzcore.optimum`) started at that point and run on the deterministic quadrature
finds the bottom of the basin it is in: each iteration polls the 26 neighbours of the
current point in one parallel core call and halves its step when none is better.
It never returns a point worse than its start under that objective.
"""

from __future__ import annotations

import dataclasses
import time
from typing import Any

import numpy as np

from .channel import Geometry
from .observation import position_from_normalised
from .optimum import _compass_search, _Objective
from .pilot import Pilot, fly
from .scenario import Scenario

DEFAULT_STEP_M = 4.0
"""Initial poll step (m, every axis): the basin around a good pilot's hover point."""
DEFAULT_TOL_M = 0.25
"""Stop once every step is below this (m), the oracle's tolerance."""
DEFAULT_MAX_ITER = 40
REFINE_RTOL = 1e-3
"""Quadrature tolerance of the refinement's objective (the core's default)."""


@dataclasses.dataclass(frozen=True)
class Refinement:
    """The refined hover point and what it cost."""

    start: np.ndarray
    point: np.ndarray
    """(3,) m, never worse than ``start`` under the objective."""
    start_outage: float
    outage: float
    """Network outage at ``point`` (quadrature at ``REFINE_RTOL``)."""
    evaluations: int
    iterations: int
    wall_s: float


def refine(
    scenario: Scenario,
    sbs: Any,
    point: Any,
    step_m: float = DEFAULT_STEP_M,
    tol_m: float = DEFAULT_TOL_M,
    max_iter: int = DEFAULT_MAX_ITER,
    geometry: Geometry = "exact3d",
) -> Refinement:
    """Compass search on the quadrature outage from ``point`` (3,) within the flight box."""
    t0 = time.perf_counter()
    sbs_arr = np.asarray(sbs, dtype=np.float64)
    start = np.asarray(point, dtype=np.float64).copy()
    if start.shape != (3,) or not np.all(np.isfinite(start)):
        raise ValueError(f"point must be three finite coordinates (x, y, z) in m, got {point!r}")
    if not (np.isfinite(step_m) and step_m > 0 and np.isfinite(tol_m) and tol_m > 0):
        raise ValueError(f"step_m = {step_m!r}, tol_m = {tol_m!r} are out of range: allowed (0, inf) m")
    lo = np.array([0.0, 0.0, scenario.h_min])
    hi = np.array([scenario.area_m, scenario.area_m, scenario.h_max])
    start = np.clip(start, lo, hi)
    objective = _Objective(scenario, sbs_arr, 1, 0, geometry, False, method="quadrature")
    value = objective(start[None, :])
    ends, vals, iterations = _compass_search(
        objective, start[None, :], value, np.full(3, float(step_m)), lo, hi, float(tol_m), int(max_iter)
    )
    return Refinement(
        start=start,
        point=ends[0],
        start_outage=float(value[0]),
        outage=float(vals[0]),
        evaluations=objective.evaluations,
        iterations=iterations,
        wall_s=time.perf_counter() - t0,
    )


def first_waypoint(pilot: Pilot, scenario: Scenario, sbs: Any, start: Any = None) -> np.ndarray:
    """The waypoint (3,) m a waypoint pilot commands first on the fixed topology ``sbs``,
    at rest at ``start`` (default the area centre at mid altitude): the instant the
    network is seen, where ``thz fly --refine`` and the evaluation's "pilot + refinement"
    start their search. The pilot's decision runs to its end at once (``anytime=False``):
    the waypoint its first calls converge to."""
    if pilot.action_mode != "waypoint":
        raise ValueError(f"a first waypoint needs a waypoint pilot, this one acts with {pilot.action_mode!r}")
    flight = fly(pilot, scenario, sbs, start=start, duration_s=scenario.dt, anytime=False)
    return position_from_normalised(scenario, flight.actions[0].astype(np.float64))


def refine_pilot(pilot: Pilot, scenario: Scenario, sbs: Any, start: Any = None) -> Refinement:
    """The pilot as it flies with the refinement: :func:`refine` from its
    :func:`first_waypoint` (the point the tracker then flies to and holds)."""
    return refine(scenario, sbs, first_waypoint(pilot, scenario, sbs, start), geometry=pilot.geometry)
