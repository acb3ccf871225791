"""The hover point with the allocation solved at every candidate: the position, ``N'_u`` and ``P'_t`` of [opt2].

:func:`joint_optimum` searches ``[0, W]^2 x [h_min, h_max]`` like :func:`thzcore.optimum`
(a coarse grid, then compass search from the best separated grid points), but the
objective at each candidate is the max outage *after* :func:`thzcore.allocate` at that
position (deterministic quadrature, so the search sees no noise). It also runs the
position-only oracle (``thzcore.optimum`` with the quadrature) and the allocation at
that oracle point, and starts a refinement there, so the joint optimum is never worse
than either under the search objective. The reported numbers are re-evaluated at the
quadrature's default tolerance.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Sequence
from typing import Any

import numpy as np
import numpy.typing as npt

from ._arrays import as_float_array
from ._checks import check_int
from .allocate import Allocation, allocate_jobs
from .channel import DEFAULT_GEOMETRY, Geometry
from .maps import _progress_bar, altitude_grid, area_grid
from .optimum import DEFAULT_TOL_M, OptimumResult, _compass_search, _positive, _separated_best, optimum
from .outage import outage
from .scenario import Scenario

DEFAULT_JOINT_GRID_XY = 8
"""Coarse grid points per side of the joint search (each candidate is a full allocation)."""
DEFAULT_JOINT_GRID_Z = 5
DEFAULT_JOINT_REFINE_STARTS = 3
DEFAULT_JOINT_MAX_ITER = 60
JOINT_CHUNK = 64
"""Candidate positions per parallel allocation call."""
WARM_SIZE_WINDOW = 2
"""Sizes searched around the nearest evaluated point's, per link, in the refinement."""


class _AllocatedObjective:
    """Max outage after the allocation at each position, cached per exact point.

    With ``warm_within`` set (m), a new point starts from the allocation of the nearest
    evaluated point within that distance, its sizes searched within ``WARM_SIZE_WINDOW``
    places (the compass polls around an iterate; the coarse grid is searched cold).
    """

    def __init__(self, scenario: Scenario, sbs: np.ndarray, options: dict[str, Any], progress: bool) -> None:
        self.scenario, self.sbs, self.options, self.progress = scenario, sbs, options, progress
        self.cache: dict[tuple[float, ...], Allocation] = {}
        self.evaluations = 0
        self.warm_within: float | None = None

    def _start(self, key: tuple[float, ...]) -> Allocation | None:
        if self.warm_within is None or not self.cache:
            return None
        pts = np.array(list(self.cache))
        d = np.linalg.norm(pts - np.array(key), axis=1)
        k = int(np.argmin(d))
        return self.cache[tuple(float(v) for v in pts[k])] if d[k] <= self.warm_within else None

    @staticmethod
    def _key(p: np.ndarray) -> tuple[float, ...]:
        return tuple(float(v) for v in p)

    def allocation(self, point: np.ndarray) -> Allocation:
        self(point[None, :])
        return self.cache[self._key(point)]

    def __call__(self, points: np.ndarray, desc: str = "search") -> np.ndarray:
        points = np.atleast_2d(points)
        keys = [self._key(p) for p in points]
        todo = sorted({k for k in keys if k not in self.cache})
        bar = _progress_bar(len(todo), self.progress and len(todo) > JOINT_CHUNK, desc)
        try:
            for s in range(0, len(todo), JOINT_CHUNK):
                part = todo[s : s + JOINT_CHUNK]
                starts = [self._start(k) for k in part]
                warm = any(st is not None for st in starts)
                done = allocate_jobs(
                    self.scenario,
                    [(np.array(k), self.sbs) for k in part],
                    **self.options,
                    starts=starts if warm else None,
                    size_window=WARM_SIZE_WINDOW if warm and self.options["size"] else None,
                )
                self.cache.update(zip(part, done, strict=True))
                self.evaluations += len(part)
                if bar is not None:
                    bar.update(len(part))
        finally:
            if bar is not None:
                bar.close()
        return np.array([self.cache[k].max for k in keys])


@dataclasses.dataclass(frozen=True)
class JointOptimumResult:
    """Hover point and allocation that minimise the max outage, against the position-only oracle."""

    point: np.ndarray
    """Joint optimum hover point (x, y, z), m."""
    allocation: Allocation
    """The allocation there (search tolerance)."""
    max: float
    """Max outage at ``point`` under ``allocation``, re-evaluated at the quadrature's default tolerance."""
    position_only: OptimumResult
    """``thzcore.optimum`` (the scenario's own powers and sizes)."""
    max_position_only: float
    """Max outage at the position-only optimum, by the quadrature at its default tolerance (the
    same estimator as ``max``, whatever ``position_only`` used)."""
    allocation_at_position_only: Allocation
    """The allocation at the position-only optimum."""
    max_allocated_at_position_only: float
    """Its max outage, re-evaluated like ``max``."""
    search: dict[str, Any]
    timing_s: dict[str, float]

    @property
    def improvement(self) -> float:
        """``1 - max / position_only.max``: what position and allocation together gain over position alone."""
        return 1.0 - self.max / self.max_position_only if self.max_position_only > 0 else 0.0

    @property
    def improvement_at_position_only(self) -> float:
        """``1 - max_allocated_at_position_only / position_only.max``: the allocation alone, at the oracle point."""
        ref = self.max_position_only
        return 1.0 - self.max_allocated_at_position_only / ref if ref > 0 else 0.0

    def to_dict(self) -> dict[str, Any]:
        return {
            "point": self.point.tolist(),
            "max": self.max,
            "allocation": self.allocation.to_dict(),
            "position_only": {
                "point": self.position_only.point.tolist(),
                "max": self.max_position_only,
                "max_as_reported": self.position_only.max,
                "method": self.position_only.method,
            },
            "allocation_at_position_only": self.allocation_at_position_only.to_dict(),
            "max_allocated_at_position_only": self.max_allocated_at_position_only,
            "improvement": self.improvement,
            "improvement_at_position_only": self.improvement_at_position_only,
            "search": self.search,
            "timing_s": self.timing_s,
        }


def _final_max(scenario: Scenario, alloc: Allocation, point: np.ndarray, sbs: np.ndarray, geometry: Geometry) -> float:
    """The allocation's max outage at the quadrature's default tolerance (not the search's)."""
    return outage(alloc.scenario(scenario), point, sbs, geometry=geometry, method="quadrature").max


def joint_optimum(
    scenario: Scenario,
    sbs: npt.ArrayLike,
    power: bool = True,
    size: bool = True,
    *,
    sizes: Sequence[int] | None = None,
    total_power_w: float | None = None,
    geometry: Geometry = DEFAULT_GEOMETRY,
    grid_xy: int = DEFAULT_JOINT_GRID_XY,
    grid_z: int = DEFAULT_JOINT_GRID_Z,
    refine_starts: int = DEFAULT_JOINT_REFINE_STARTS,
    tol_m: float = DEFAULT_TOL_M,
    max_iter: int = DEFAULT_JOINT_MAX_ITER,
    progress: bool = False,
    position_only: OptimumResult | None = None,
) -> JointOptimumResult:
    """Hover point minimising the max outage after :func:`thzcore.allocate` (``power``, ``size``,
    ``sizes``, ``total_power_w`` as there) over ``[0, W]^2 x [h_min, h_max]`` for SBSs ``sbs`` (M_s, 2).

    Grid ``grid_xy`` x ``grid_xy`` x ``grid_z`` (default 8 x 8 x 5, full allocations), then
    compass search (steps halved to ``tol_m``) from the ``refine_starts`` best separated grid
    points and from the position-only oracle, each poll warm-started from the nearest
    evaluated point (sizes within 2 places of its); every refinement end is then allocated
    afresh (full size search) and the best wins. ``position_only``: a ``thzcore.optimum`` result to compare
    with (default: computed here with the quadrature).
    """
    t0 = time.perf_counter()
    sbs_arr = as_float_array("sbs", sbs)
    if sbs_arr.ndim != 2 or sbs_arr.shape[1] != 2 or len(sbs_arr) == 0:
        raise ValueError(f"sbs must have shape (M_s, 2) with M_s >= 1, got {sbs_arr.shape}")
    grid_xy = check_int("grid_xy", grid_xy, 2, 1000)
    grid_z = check_int("grid_z", grid_z, 1, 1000)
    refine_starts = check_int("refine_starts", refine_starts, 1, 1000)
    max_iter = check_int("max_iter", max_iter, 0, 100_000)
    tol_m = _positive("tol_m", tol_m)
    options: dict[str, Any] = {
        "power": power,
        "size": size,
        "sizes": sizes,
        "total_power_w": total_power_w,
        "geometry": geometry,
        "least_power": False,  # the search needs the max only; the winner is trimmed below
    }
    if position_only is None:
        position_only = optimum(scenario, sbs_arr, geometry=geometry, method="quadrature", progress=progress)
    t_position = time.perf_counter()
    objective = _AllocatedObjective(scenario, sbs_arr, options, progress)

    xs, zs = area_grid(scenario, grid_xy), altitude_grid(scenario, grid_z)
    gx, gy, gz = np.meshgrid(xs, xs, zs, indexing="ij")
    grid_pts = np.column_stack([gx.ravel(), gy.ravel(), gz.ravel()])
    grid_vals = objective(grid_pts, desc="joint grid")
    t_grid = time.perf_counter()

    h_min, h_max = scenario.h_min, scenario.h_max
    spacing = np.array([xs[1] - xs[0], xs[1] - xs[0], (zs[1] - zs[0]) if len(zs) > 1 else (h_max - h_min) / 2])
    best = _separated_best(grid_vals, grid_pts, refine_starts, min_sep=1.5 * spacing)
    starts = np.vstack([grid_pts[best], position_only.point[None, :]])
    start_names = [f"grid#{r}" for r in range(len(best))] + ["position_only"]
    start_vals = objective(starts)
    # the polls of the refinement lie within one grid spacing of an evaluated iterate
    objective.warm_within = float(np.linalg.norm(spacing))
    lo, hi = np.array([0.0, 0.0, h_min]), np.array([scenario.area_m, scenario.area_m, h_max])
    ends, end_vals, iterations = _compass_search(objective, starts, start_vals, spacing / 2, lo, hi, tol_m, max_iter)
    t_refine = time.perf_counter()

    # Every refinement end allocated afresh (full size search, powers trimmed to the least
    # that hold the level); the best of them wins.
    # The oracle point itself is a candidate too, so the joint optimum is never worse than the
    # allocation at the position-only optimum.
    full = {**options, "least_power": True}
    candidates = np.vstack([ends, position_only.point[None, :]])
    fresh = allocate_jobs(scenario, [(e, sbs_arr) for e in candidates], **full)
    finals = [_final_max(scenario, a, e, sbs_arr, geometry) for a, e in zip(fresh, candidates, strict=True)]
    win = int(np.argmin(finals))
    point, alloc, final = candidates[win], fresh[win], finals[win]
    at_oracle, final_oracle = fresh[-1], finals[-1]
    plain_oracle = outage(scenario, position_only.point, sbs_arr, geometry=geometry, method="quadrature").max
    t_final = time.perf_counter()
    return JointOptimumResult(
        point=point,
        allocation=alloc,
        max=final,
        position_only=position_only,
        max_position_only=plain_oracle,
        allocation_at_position_only=at_oracle,
        max_allocated_at_position_only=final_oracle,
        search={
            "grid": [grid_xy, grid_xy, len(zs)],
            "grid_best_value": float(np.min(grid_vals)),
            "starts": [
                {"name": n, "point": s.tolist(), "value": float(v), "end": e.tolist(), "end_value": float(ev)}
                for n, s, v, e, ev in zip(start_names, starts, start_vals, ends, end_vals, strict=True)
            ],
            "chosen_from": (start_names + ["position_only_point"])[win],
            "iterations": iterations,
            "allocations": objective.evaluations,
            "search_value": float(end_vals[win]) if win < len(ends) else float(start_vals[-1]),
        },
        timing_s={
            "position_only": t_position - t0,
            "grid": t_grid - t_position,
            "refine": t_refine - t_grid,
            "final": t_final - t_refine,
            "total": t_final - t0,
        },
    )


__all__ = ["JointOptimumResult", "joint_optimum"]
