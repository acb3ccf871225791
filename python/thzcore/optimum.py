"""The best hover point (the oracle every trajectory is measured against) and the minimum flight time.

``optimum`` minimises the network outage ``max_i P_out,i`` over the feasible box
``[0, W]^2 x [h_min, h_max]``:

1. a coarse 3-D grid, evaluated by the Rust core in parallel: screened with few
   Monte Carlo draws (``screen_samples``), and its best ``screen_keep`` points (plus
   the best well-separated ones) evaluated again under the search objective;
2. compass (pattern) search from the best few well-separated grid points and from
   the baseline points, with shrinking steps, inside the box;
3. a final evaluation with many more draws and an independent seed.

Stages 1 and 2 use one seed and one sample count everywhere (common random
numbers): every candidate sees the same fluctuation draws, so comparing two
candidates compares geometry, not noise. The search objective is therefore a
deterministic function, and the returned point is never worse than any grid
point the screen kept or any baseline point *under that objective* (with
``screen_samples=None``, never worse than any grid point). The screen only picks
where the refinement starts; with the default 1024 draws it costs 1/8 of evaluating
the grid under the objective, which was most of the search's time. Stage 3 re-estimates the
winner and the baselines on fresh draws, so the reported numbers carry no
selection bias from the search.

``min_time_profile`` is the straight-line rest-to-rest flight under ``v_max``
and ``a_max`` (bang-coast-bang): a lower bound on any trajectory's time.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import numpy.typing as npt

from . import _core
from ._arrays import as_float_array, check_memory
from ._checks import check_flight_point, check_int
from .channel import DEFAULT_GEOMETRY, Geometry, link_budget
from .maps import altitude_grid, area_grid, evaluate_points
from .outage import DEFAULT_METHOD, Method, PerLinkSummary
from .scenario import Scenario

DEFAULT_GRID_XY = 16
DEFAULT_GRID_Z = 11
DEFAULT_SEARCH_SAMPLES = 8192
DEFAULT_FINAL_SAMPLES = 500_000
DEFAULT_REFINE_STARTS = 4
DEFAULT_BASELINE_Z_POINTS = 101
DEFAULT_FIXED_Z = 60.0
DEFAULT_TOL_M = 0.25
DEFAULT_MAX_ITER = 80
DEFAULT_SCREEN_SAMPLES = 1024
DEFAULT_SCREEN_KEEP = 64
# With a screen, the refinement's last halvings of its step (down to below tol_m) run under
# the search objective and the ones before under the screen's draws.
SCREEN_FINE_HALVINGS = 4


# -- minimum-time flight -----------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class FlightPhase:
    """One phase of the profile: constant acceleration ``accel`` (m/s^2) for ``duration_s``."""

    name: str
    duration_s: float
    distance_m: float
    start_speed: float
    end_speed: float
    accel: float

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


@dataclasses.dataclass(frozen=True)
class FlightProfile:
    """Rest-to-rest straight-line flight of ``distance_m`` at full acceleration, cruise, full braking."""

    distance_m: float
    v_max: float
    a_max: float
    total_time_s: float
    peak_speed: float
    phases: tuple[Any, ...]
    """(accelerate, cruise, decelerate); the cruise lasts 0 s when v_max is never reached."""

    @property
    def triangular(self) -> bool:
        """True when the UAV never reaches v_max (distance < v_max^2 / a_max)."""
        return self.distance_m < self.v_max**2 / self.a_max

    def to_dict(self) -> dict[str, Any]:
        return {
            "distance_m": self.distance_m,
            "v_max": self.v_max,
            "a_max": self.a_max,
            "total_time_s": self.total_time_s,
            "peak_speed": self.peak_speed,
            "triangular": self.triangular,
            "phases": [p.to_dict() for p in self.phases],
        }


def _positive(name: str, value: float) -> float:
    value = float(value)
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"{name} = {value!r} is out of range: allowed (0, inf)")
    return value


def min_time_profile(distance: float, v_max: float, a_max: float) -> FlightProfile:
    """Minimum time to fly ``distance`` m from rest to rest with |v| <= v_max (m/s), |a| <= a_max (m/s^2).

    Long flights (distance >= v_max^2 / a_max): accelerate for v_max / a_max,
    cruise, brake; T = d / v_max + v_max / a_max. Short flights never reach
    v_max: accelerate to sqrt(a d) half-way and brake; T = 2 sqrt(d / a_max).
    """
    d = float(distance)
    if not (math.isfinite(d) and d >= 0):
        raise ValueError(f"distance = {distance!r} is out of range: allowed [0, inf) m")
    v = _positive("v_max", v_max)
    a = _positive("a_max", a_max)
    if d >= v * v / a:
        t_acc = v / a
        d_acc = 0.5 * v * t_acc
        t_cruise = (d - 2.0 * d_acc) / v
        peak = v
    else:
        t_acc = math.sqrt(d / a)
        d_acc = 0.5 * d
        t_cruise = 0.0
        peak = a * t_acc
    phases = (
        FlightPhase("accelerate", t_acc, d_acc, 0.0, peak, a),
        FlightPhase("cruise", t_cruise, d - 2.0 * d_acc, peak, peak, 0.0),
        FlightPhase("decelerate", t_acc, d_acc, peak, 0.0, -a),
    )
    return FlightProfile(d, v, a, 2.0 * t_acc + t_cruise, peak, phases)


# -- result types ------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class PointOutage(PerLinkSummary):
    """Final (high-sample) outage of one hover point."""

    name: str
    description: str
    point: np.ndarray
    per_link: np.ndarray
    stderr: np.ndarray
    search_value: float
    """Network outage of this point under the search objective (search seed and samples)."""

    def to_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "description": self.description,
            "point": self.point.tolist(),
            "per_link": self.per_link.tolist(),
            "stderr": self.stderr.tolist(),
            "max": self.max,
            "max_stderr": self.max_stderr,
            "search_value": self.search_value,
        }


@dataclasses.dataclass(frozen=True)
class OptimumResult(PerLinkSummary):
    """The best hover point, its final outage estimate, the baselines and the flight to it."""

    point: np.ndarray
    """(x, y, z), m."""
    per_link: np.ndarray
    """Final estimate of P_out,i at ``point``."""
    stderr: np.ndarray
    p_los: np.ndarray
    samples: int
    """Draws of the final evaluation."""
    seed: int
    """Seed of the final evaluation (independent of the search seed)."""
    geometry: str
    method: str
    p_out_th: float
    search_value: float
    """Network outage at ``point`` under the search objective (``search_samples``, ``search_seed``)."""
    search_samples: int
    search_seed: int
    chosen_from: str
    """Which start the winning refinement began at (``grid#k`` or a baseline's name), or
    ``baseline:<name>`` when the final-draw guard picked an unrefined baseline point."""
    baselines: tuple[PointOutage, ...]
    """``PointOutage`` of each baseline, evaluated with the same final draws."""
    start: np.ndarray
    start_is_default: bool
    flight: FlightProfile
    grid: dict[str, Any]
    refinement: dict[str, Any]
    timing_s: dict[str, Any]

    def baseline(self, name: str) -> PointOutage:
        for b in self.baselines:
            if b.name == name:
                return b
        raise KeyError(name)

    def to_dict(self) -> dict[str, Any]:
        return {
            "point": self.point.tolist(),
            "per_link": self.per_link.tolist(),
            "stderr": self.stderr.tolist(),
            "max": self.max,
            "max_stderr": self.max_stderr,
            "argmax": self.argmax,
            "qos": self.qos,
            "p_los": self.p_los.tolist(),
            "samples": self.samples,
            "seed": self.seed,
            "geometry": self.geometry,
            "method": self.method,
            "search_value": self.search_value,
            "search_samples": self.search_samples,
            "search_seed": self.search_seed,
            "chosen_from": self.chosen_from,
            "baselines": [b.to_dict() for b in self.baselines],
            "start": self.start.tolist(),
            "start_is_default": self.start_is_default,
            "flight": self.flight.to_dict(),
            "grid": self.grid,
            "refinement": self.refinement,
            "timing_s": self.timing_s,
        }


# -- the search ----------------------------------------------------------------------------


class _Objective:
    """Network outage under the search's common random numbers, with a cache of visited points."""

    def __init__(
        self,
        scenario: Scenario,
        sbs: np.ndarray,
        samples: int,
        seed: int,
        geometry: Geometry,
        progress: bool,
        method: Method = DEFAULT_METHOD,
    ) -> None:
        self.args = (scenario, sbs, samples, seed, geometry)
        self.method = method
        self.progress = progress
        self.cache: dict[tuple[float, ...], float] = {}
        self.evaluations = 0
        self.calls = 0

    @staticmethod
    def _key(p: np.ndarray) -> tuple[float, ...]:
        # Exact coordinates: the cached value must be the value at exactly this point.
        return tuple(float(v) for v in p)

    def __call__(self, points: np.ndarray, desc: str = "search") -> np.ndarray:
        points = np.atleast_2d(points)
        keys = [self._key(p) for p in points]
        todo = sorted({k for k in keys if k not in self.cache})
        if todo:
            scenario, sbs, samples, seed, geometry = self.args
            ev = evaluate_points(
                scenario,
                np.array(todo),
                sbs,
                samples,
                seed,
                geometry,
                progress=self.progress,
                desc=desc,
                method=self.method,
            )
            self.cache.update(zip(todo, ev.max.tolist(), strict=True))
            self.evaluations += len(todo)
            self.calls += 1
        return np.array([self.cache[k] for k in keys])


def _separated_best(values: np.ndarray, points: np.ndarray, count: int, min_sep: np.ndarray) -> list[int]:
    """Indices of the ``count`` lowest values whose points differ by more than ``min_sep`` in some axis.

    Spreading the refinement starts over different basins guards against a
    single local minimum (max of several links is not convex).
    """
    chosen: list[int] = []
    for k in np.argsort(values, kind="stable"):
        if all(np.any(np.abs(points[k] - points[j]) > min_sep) for j in chosen):
            chosen.append(int(k))
            if len(chosen) == count:
                break
    return chosen


# Poll directions: the 26 neighbours of a cube ({-1, 0, 1}^3 without 0). The network
# outage is a max over links, whose valleys run along diagonal ridges where two links
# tie; the 6 axis directions alone stall on such ridges.
_POLL_DIRECTIONS = np.array(
    [(i, j, k) for i in (-1, 0, 1) for j in (-1, 0, 1) for k in (-1, 0, 1) if (i, j, k) != (0, 0, 0)], dtype=float
)


def _halvings(step: np.ndarray, tol: float) -> int:
    """Halvings of ``step`` until every component is below ``tol`` (as ``_compass_search`` stops)."""
    n = 0
    while np.any(step / 2.0**n >= tol):
        n += 1
    return n


def _compass_search(
    objective: Callable[[np.ndarray], np.ndarray],
    starts: np.ndarray,
    start_values: np.ndarray,
    step: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    tol: float,
    max_iter: int,
) -> tuple[np.ndarray, np.ndarray, int]:
    """Compass search from every start at once; polls of all live starts go in one core call.

    A start moves to its best poll when that is strictly better, else halves its
    step; it stops when every step is below ``tol`` m. Polls are clipped to the
    box (the search's own trial points, never a user value), so iterates stay feasible.
    """
    pos = starts.astype(float).copy()
    val = start_values.astype(float).copy()
    steps = np.tile(step.astype(float), (len(pos), 1))
    live = np.ones(len(pos), dtype=bool)
    iterations = 0
    dirs = _POLL_DIRECTIONS
    while live.any() and iterations < max_iter:
        iterations += 1
        idx = np.flatnonzero(live)
        polls = np.clip(pos[idx, None, :] + dirs[None, :, :] * steps[idx, None, :], lo, hi)  # (L, D, 3)
        pv = objective(polls.reshape(-1, 3)).reshape(len(idx), len(dirs))
        for row, k in enumerate(idx):
            j = int(np.argmin(pv[row]))
            if pv[row, j] < val[k]:
                pos[k], val[k] = polls[row, j], pv[row, j]
            else:
                steps[k] *= 0.5
            if np.all(steps[k] < tol):
                live[k] = False
    return pos, val, iterations


def optimum(
    scenario: Scenario,
    sbs: npt.ArrayLike,
    start: npt.ArrayLike | None = None,
    seed: int = 0,
    geometry: Geometry = DEFAULT_GEOMETRY,
    grid_xy: int = DEFAULT_GRID_XY,
    grid_z: int = DEFAULT_GRID_Z,
    search_samples: int = DEFAULT_SEARCH_SAMPLES,
    final_samples: int = DEFAULT_FINAL_SAMPLES,
    final_seed: int | None = None,
    refine_starts: int = DEFAULT_REFINE_STARTS,
    baseline_z_points: int = DEFAULT_BASELINE_Z_POINTS,
    fixed_z: float = DEFAULT_FIXED_Z,
    tol_m: float = DEFAULT_TOL_M,
    max_iter: int = DEFAULT_MAX_ITER,
    progress: bool = False,
    method: Method = DEFAULT_METHOD,
    screen_samples: int | None = DEFAULT_SCREEN_SAMPLES,
    screen_keep: int = DEFAULT_SCREEN_KEEP,
) -> OptimumResult:
    """Hover point minimising ``max_i P_out,i`` over ``[0, W]^2 x [h_min, h_max]`` for SBSs ``sbs`` (M_s, 2).

    ``method``: the outage estimator of search and final evaluation, "mc" (default)
    or the deterministic "quadrature" (``samples`` and seeds then play no role).

    ``seed``/``search_samples`` drive the grid and the refinement (common random
    numbers); ``final_seed`` (default ``seed + 1``) and ``final_samples`` the
    final evaluation of the winner and the baselines. ``start`` (x, y, z), m,
    is where the minimum-time flight begins (default: the area centre at
    ``h_min``). Baselines: the SBS centroid at its best altitude (``baseline_z_points``
    altitudes over ``[h_min, h_max]``) and the centroid at ``fixed_z`` m (omitted
    when ``fixed_z`` is outside ``[h_min, h_max]``). Both baseline points also
    start a refinement, so under the search objective the optimum is never
    worse than either.

    ``screen_samples`` draws (seed ``seed``, Monte Carlo whatever ``method``) screen the
    grid; its ``screen_keep`` best points and its ``refine_starts`` best well-separated
    ones are then evaluated under the search objective, and the refinement starts from
    the best well-separated among those. ``screen_samples=None`` (or a value not below
    ``search_samples`` with ``method="mc"``) evaluates the whole grid under the objective.
    """
    t0 = time.perf_counter()
    sbs_arr = as_float_array("sbs", sbs)
    if sbs_arr.ndim != 2 or sbs_arr.shape[1] != 2 or len(sbs_arr) == 0:
        raise ValueError(f"sbs must have shape (M_s, 2) with M_s >= 1, got {sbs_arr.shape}")
    seed = check_int("seed", seed, 0, _core.MAX_SEED - 1)  # the final seed defaults to seed + 1
    final_seed = seed + 1 if final_seed is None else check_int("final_seed", final_seed, 0, _core.MAX_SEED)
    if final_seed == seed:
        raise ValueError(f"final_seed = {final_seed} is out of range: it must differ from seed = {seed}")
    grid_xy = check_int("grid_xy", grid_xy, 2, 1000)
    grid_z = check_int("grid_z", grid_z, 1, 1000)
    refine_starts = check_int("refine_starts", refine_starts, 1, 1000)
    baseline_z_points = check_int("baseline_z_points", baseline_z_points, 1, 100_000)
    max_iter = check_int("max_iter", max_iter, 0, 100_000)
    if screen_samples is not None:
        screen_samples = check_int("screen_samples", screen_samples, 1, _core.MAX_SAMPLES)
        if method == "mc" and screen_samples >= search_samples:
            screen_samples = None  # a screen as costly as the objective itself
    screen_keep = check_int("screen_keep", screen_keep, 1, 10**9)
    tol_m = _positive("tol_m", tol_m)
    fixed_z = float(fixed_z)
    if not math.isfinite(fixed_z):
        raise ValueError(f"fixed_z = {fixed_z!r} is out of range: allowed a finite altitude in m")
    start_is_default = start is None
    w, h_min, h_max = scenario.area_m, scenario.h_min, scenario.h_max
    outside = np.flatnonzero(~np.all((sbs_arr >= 0) & (sbs_arr <= w), axis=1))
    if outside.size:
        i = int(outside[0])
        # The search box and the centroid baselines assume the SBSs lie in the area.
        raise ValueError(
            f"sbs[{i}] = ({sbs_arr[i, 0]:g}, {sbs_arr[i, 1]:g}) is out of range: allowed x, y in [0, area_m = {w:g}] m"
        )
    start_arr = np.array([w / 2, w / 2, h_min]) if start is None else check_flight_point(scenario, "start", start)
    lo, hi = np.array([0.0, 0.0, h_min]), np.array([w, w, h_max])
    # Every grid point stays in the objective's cache (a tuple key and a float, about 250 B)
    # and passes through the grid arrays and one evaluation (about 100 B).
    points = grid_xy * grid_xy * grid_z
    check_memory("grid_xy", f"{grid_xy} (with grid_z = {grid_z}: {points} points)", 350.0 * points)
    objective = _Objective(scenario, sbs_arr, search_samples, seed, geometry, progress, method)

    # 1. Coarse grid (both box faces included), in one or a few parallel calls.
    xs, zs = area_grid(scenario, grid_xy), altitude_grid(scenario, grid_z)
    gx, gy, gz = np.meshgrid(xs, xs, zs, indexing="ij")
    grid_pts = np.column_stack([gx.ravel(), gy.ravel(), gz.ravel()])
    spacing = np.array([xs[1] - xs[0], xs[1] - xs[0], (zs[1] - zs[0]) if len(zs) > 1 else (h_max - h_min) / 2])
    if screen_samples is None:
        kept = np.arange(len(grid_pts))
        grid_screen = None
    else:
        screen = evaluate_points(
            scenario, grid_pts, sbs_arr, screen_samples, seed, geometry, progress=progress, desc="grid screen"
        ).max
        order = np.argsort(screen, kind="stable")[:screen_keep]
        spread = _separated_best(screen, grid_pts, refine_starts, min_sep=1.5 * spacing)
        kept = np.unique(np.concatenate([order, np.asarray(spread, dtype=np.int64)]))
        grid_screen = screen
    grid_vals = np.full(len(grid_pts), np.inf)
    grid_vals[kept] = objective(grid_pts[kept], desc="coarse grid")
    t_grid = time.perf_counter()

    # Baselines: the SBS centroid, at its best altitude (1-D grid) and at fixed_z.
    centroid = sbs_arr.mean(axis=0)
    bz = altitude_grid(scenario, baseline_z_points)
    bz_vals = objective(
        np.column_stack([np.full_like(bz, centroid[0]), np.full_like(bz, centroid[1]), bz]), desc="baseline altitudes"
    )
    kz = int(np.argmin(bz_vals))
    baseline_pts = [
        (
            "centroid_best_z",
            f"above the SBS centroid at its best altitude (best of {len(bz)} over [h_min, h_max])",
            np.array([centroid[0], centroid[1], bz[kz]]),
        )
    ]
    omitted = []
    if h_min <= fixed_z <= h_max:
        baseline_pts.append(
            (
                f"centroid_z{fixed_z:g}",
                f"above the SBS centroid at a fixed {fixed_z:g} m",
                np.array([centroid[0], centroid[1], fixed_z]),
            )
        )
    else:
        omitted.append(f"centroid at {fixed_z:g} m: outside [h_min, h_max] = [{h_min:g}, {h_max:g}] m")

    # 2. Refinement from the best separated grid points and from the baselines.
    grid_best = kept[_separated_best(grid_vals[kept], grid_pts[kept], refine_starts, min_sep=1.5 * spacing)]
    start_names = [f"grid#{r}" for r in range(len(grid_best))] + [b[0] for b in baseline_pts]
    start_pts = np.vstack([grid_pts[grid_best]] + [b[2] for b in baseline_pts])
    start_vals = objective(start_pts)
    if screen_samples is None:
        ends, end_vals, iterations = _compass_search(
            objective, start_pts, start_vals, spacing / 2, lo, hi, tol_m, max_iter
        )
        screen_iterations = 0
    else:
        # The large steps under the screen's draws (where a step moves the outage by far
        # more than their noise), the last SCREEN_FINE_HALVINGS halvings under the
        # objective. A start whose screened end is worse under the objective than the
        # start itself refines from the start instead, so every end is still no worse
        # than its start under the objective.
        screened = _Objective(scenario, sbs_arr, screen_samples, seed, geometry, progress, "mc")
        coarse_tol = tol_m * 2.0**SCREEN_FINE_HALVINGS
        mids, _, screen_iterations = _compass_search(
            screened, start_pts, screened(start_pts), spacing / 2, lo, hi, coarse_tol, max_iter
        )
        mid_vals = objective(mids)
        back = mid_vals > start_vals
        mids[back], mid_vals[back] = start_pts[back], start_vals[back]
        fine_step = spacing / 2 / 2.0 ** _halvings(spacing / 2, coarse_tol)
        ends, end_vals, iterations = _compass_search(objective, mids, mid_vals, fine_step, lo, hi, tol_m, max_iter)
    win = int(np.argmin(end_vals))  # first (best grid start) on ties
    t_refine = time.perf_counter()

    # 3. Final evaluation: every refinement end and the baselines on the same fresh draws.
    nb = len(baseline_pts)
    final_pts = np.vstack([b[2] for b in baseline_pts] + [ends])
    # Refinements often end at the very same point; each distinct point is evaluated once
    # (the same draws at every point, so a point's numbers do not depend on the batch).
    distinct, row_of = np.unique(final_pts, axis=0, return_inverse=True)
    once = evaluate_points(scenario, distinct, sbs_arr, final_samples, final_seed, geometry, method=method)
    row_of = row_of.reshape(-1)
    final = dataclasses.replace(once, positions=final_pts, per_link=once.per_link[row_of], stderr=once.stderr[row_of])
    baselines = tuple(
        PointOutage(name, desc, p, final.per_link[k], final.stderr[k], float(objective(p[None, :])[0]))
        for k, (name, desc, p) in enumerate(baseline_pts)
    )
    # Guard: the search objective has finite draws. Should another candidate beat the
    # winner on the fresh draws by more than 2 combined standard errors, take it, so the
    # reported optimum is never worse than a baseline (or another end) beyond the noise.
    fmax, fse = final.max, final.max_stderr
    w_row = nb + win
    margin = fmax[w_row] - fmax - 2.0 * np.hypot(fse[w_row], fse)
    switched = None
    if np.any(margin > 0):
        row = int(np.argmin(np.where(margin > 0, fmax, np.inf)))
        to = f"baseline:{baseline_pts[row][0]}" if row < nb else start_names[row - nb]
        switched = {"from": start_names[win], "to": to}
        win_point, win_value = final_pts[row], float(objective(final_pts[row][None, :])[0])
        w_row, chosen = row, switched["to"]
    else:
        win_point, win_value, chosen = ends[win], float(end_vals[win]), start_names[win]
    p_los = np.asarray(link_budget(scenario, win_point, sbs_arr).p_los)
    t_final = time.perf_counter()

    flight = min_time_profile(float(np.linalg.norm(win_point - start_arr)), scenario.v_max, scenario.a_max)
    gk = int(np.argmin(grid_vals))
    return OptimumResult(
        point=win_point,
        per_link=final.per_link[w_row],
        stderr=final.stderr[w_row],
        p_los=p_los,
        samples=final.samples,
        seed=final_seed,
        geometry=geometry,
        method=method,
        p_out_th=scenario.p_out_th,
        search_value=win_value,
        search_samples=int(search_samples),
        search_seed=seed,
        chosen_from=chosen,
        baselines=baselines,
        start=start_arr,
        start_is_default=start_is_default,
        flight=flight,
        grid={
            "shape": [grid_xy, grid_xy, len(zs)],
            "points": int(len(grid_pts)),
            "spacing_m": spacing.tolist(),
            "best_point": grid_pts[gk].tolist(),
            "best_value": float(grid_vals[gk]),
            # over the whole grid: the screen's values when it screened
            "median_value": float(np.median(grid_vals if grid_screen is None else grid_screen)),
            "worst_value": float(np.max(grid_vals if grid_screen is None else grid_screen)),
            "samples": int(search_samples),
            "seed": seed,
            "screen_samples": screen_samples,
            "evaluated": int(len(kept)),
        },
        refinement={
            "method": "compass search, common random numbers, steps halved to < tol_m",
            "starts": [
                {"name": n, "point": p.tolist(), "value": float(v), "end": e.tolist(), "end_value": float(ev)}
                for n, p, v, e, ev in zip(start_names, start_pts, start_vals, ends, end_vals, strict=True)
            ],
            "iterations": iterations,
            "screen_iterations": screen_iterations,
            "tol_m": tol_m,
            "evaluations": objective.evaluations,
            "core_calls": objective.calls,
            "baselines_omitted": omitted,
            "switched_on_final": switched,
        },
        timing_s={
            "grid": t_grid - t0,
            "refine": t_refine - t_grid,
            "final": t_final - t_refine,
            "total": t_final - t0,
        },
    )


__all__ = ["FlightPhase", "FlightProfile", "OptimumResult", "PointOutage", "min_time_profile", "optimum"]
