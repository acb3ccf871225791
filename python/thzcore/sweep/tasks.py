"""The built-in sweep tasks. Each is one function over one grid point (see :mod:`.registry`).

Defaults are the library's own (read from the functions' signatures and module
constants), so a sweep computes exactly what the matching ``thz`` command or API
call computes.
"""

from __future__ import annotations

import functools
import inspect
from typing import Annotated, Any

from .. import _core
from .._checks import check_flight_point
from ..allocate import allocate
from ..channel import DEFAULT_GEOMETRY, GEOMETRIES, Geometry
from ..evaluation import FLIGHT_S
from ..maps import check_altitude, outage_map
from ..optimum import (
    DEFAULT_FINAL_SAMPLES,
    DEFAULT_FIXED_Z,
    DEFAULT_GRID_XY,
    DEFAULT_GRID_Z,
    DEFAULT_REFINE_STARTS,
    DEFAULT_SEARCH_SAMPLES,
    optimum,
)
from ..outage import DEFAULT_METHOD, DEFAULT_SAMPLES, METHODS, Method, outage
from ..scenario import Scenario
from .params import PILOT_DIGEST, Choice, Count, Counts, Flag, Maybe, PilotFile, Point, Real
from .registry import TaskContext, task

Seed = Annotated[int, Count(0, 2**63 - 2)]
Samples = Annotated[int, Count(1, _core.MAX_SAMPLES)]
MethodParam = Annotated[Method, Choice(METHODS)]
GeometryParam = Annotated[Geometry, Choice(GEOMETRIES)]
Position = Annotated[list[float], Point(3)]
GridSize = Annotated[int, Count(2, 1000)]
Altitudes = Annotated[int, Count(1, 1000)]
Rtol = Annotated[float | None, Maybe(Real(0.0, _core.QUAD_MAX_TOL))]
"""A quadrature's relative tolerance, the core's one rule for every caller: [0, QUAD_MAX_TOL]
(0 leaves the absolute tolerance alone, 1e-12: valid, and about 1000 times the work of 1e-2)."""


def _default(fn: Any, name: str) -> Any:
    return inspect.signature(fn).parameters[name].default


MAP_NX = _default(outage_map, "nx")
MAP_NZ = _default(outage_map, "nz")
MAP_SAMPLES = _default(outage_map, "samples")


def _start_in_box(scenario: Scenario, params: dict[str, Any], given: frozenset[str]) -> None:
    if params["start"] is not None:
        check_flight_point(scenario, "params.start", params["start"])


def _altitude_in_range(scenario: Scenario, params: dict[str, Any], given: frozenset[str]) -> None:
    if params["z"] is not None:
        check_altitude(scenario, params["z"], "params.z")


def _uav_above_ground(uav: list[float]) -> None:
    """What the core refuses of a position (a grid point must fail here, before any task, not
    in its task): the calculators evaluate any position above the ground, inside the flight
    box or not."""
    if not uav[2] > 0.0:
        raise ValueError(
            f"params.uav = {uav} is out of range: allowed z > 0 m (any position above the ground; "
            "the flight box [0, W]^2 x [h_min, h_max] is not required)"
        )


def _outage_inputs(scenario: Scenario, params: dict[str, Any], given: frozenset[str]) -> None:
    _uav_above_ground(params["uav"])
    # (thzcore.outage refuses rtol with Monte Carlo: here before task 1. `samples` is not refused
    # with the quadrature: a method axis shares one [params] table, whose samples are the mc points')
    if params["method"] != "quadrature" and params["rtol"] is not None:
        raise ValueError(f"params.rtol applies only to method = 'quadrature', not {params['method']!r}")


def _allocation_inputs(scenario: Scenario, params: dict[str, Any], given: frozenset[str]) -> None:
    _uav_above_ground(params["uav"])
    if params["total_power_w"] is not None and not params["power"]:
        raise ValueError("params.total_power_w budgets the allocated powers: it needs params.power = true")
    if params["sizes"] is not None and not params["size"]:
        raise ValueError("params.sizes sets the sizes the allocation searches: it needs params.size = true")


@task("outage", "outage of every link at one UAV position (thzcore.outage)", check=_outage_inputs)
def outage_at_point(
    ctx: TaskContext,
    *,
    uav: Position,
    samples: Samples = DEFAULT_SAMPLES,
    seed: Seed = 0,
    method: MethodParam = DEFAULT_METHOD,
    geometry: GeometryParam = DEFAULT_GEOMETRY,
    rtol: Rtol = None,
) -> dict[str, Any]:
    r = outage(ctx.scenario, uav, ctx.sbs, samples, seed, geometry, method=method, rtol=rtol)
    return {
        "max": r.max,
        "max_stderr": r.max_stderr,
        "argmax": r.argmax,
        "qos": r.qos,
        "per_link": r.per_link,
        "stderr": r.stderr,
        "p_los": r.p_los,
        "samples": r.samples,
    }


@task("optimum", "the oracle hover point and its baselines (thzcore.optimum)", check=_start_in_box)
def optimum_point(
    ctx: TaskContext,
    *,
    seed: Seed = 0,
    method: MethodParam = DEFAULT_METHOD,
    geometry: GeometryParam = DEFAULT_GEOMETRY,
    grid_xy: GridSize = DEFAULT_GRID_XY,
    grid_z: Altitudes = DEFAULT_GRID_Z,
    search_samples: Samples = DEFAULT_SEARCH_SAMPLES,
    final_samples: Samples = DEFAULT_FINAL_SAMPLES,
    refine_starts: Annotated[int, Count(1, 1000)] = DEFAULT_REFINE_STARTS,
    fixed_z: Annotated[float, Real(-1e4, 1e4)] = DEFAULT_FIXED_Z,
    start: Annotated[list[float] | None, Maybe(Point(3))] = None,
) -> dict[str, Any]:
    r = optimum(
        ctx.scenario,
        ctx.sbs,
        start=start,
        seed=seed,
        geometry=geometry,
        grid_xy=grid_xy,
        grid_z=grid_z,
        search_samples=search_samples,
        final_samples=final_samples,
        refine_starts=refine_starts,
        fixed_z=fixed_z,
        method=method,
    )
    out: dict[str, Any] = {
        "point": r.point,
        "max": r.max,
        "max_stderr": r.max_stderr,
        "argmax": r.argmax,
        "qos": r.qos,
        "per_link": r.per_link,
        "stderr": r.stderr,
        "search_value": r.search_value,
        "chosen_from": r.chosen_from,
        "flight_time_s": r.flight.total_time_s,
    }
    best_z = r.baseline("centroid_best_z")
    out.update({"centroid_best_z_point": best_z.point, "centroid_best_z_max": best_z.max})
    fixed = [b for b in r.baselines if b.name != "centroid_best_z"]
    out["centroid_fixed_z_max"] = fixed[0].max if fixed else None
    return out


@task(
    "map",
    "network outage over an x-y grid, fixed or best altitude per cell (thzcore.outage_map)",
    check=_altitude_in_range,
)
def map_grid(
    ctx: TaskContext,
    *,
    z: Annotated[float | None, Maybe(Real(0.0, 1e4))] = None,
    nx: GridSize = MAP_NX,
    nz: Altitudes = MAP_NZ,
    samples: Samples = MAP_SAMPLES,
    seed: Seed = 0,
    method: MethodParam = DEFAULT_METHOD,
    geometry: GeometryParam = DEFAULT_GEOMETRY,
) -> dict[str, Any]:
    m = outage_map(
        ctx.scenario, ctx.sbs, z=z, nx=nx, nz=nz, samples=samples, seed=seed, geometry=geometry, method=method
    )
    cell = m.optimum_cell()
    return {
        "best_point": cell["point"],
        "best_max": cell["max"],
        "best_max_stderr": cell["max_stderr"],
        "worst_max": float(m.max.max()),
        "xs": m.xs,
        "map_max": m.max,
        "map_best_z": m.best_z,
    }


@task(
    "allocate",
    "powers and array sizes of the serving antennas at one UAV position (thzcore.allocate)",
    check=_allocation_inputs,
)
def allocate_at_point(
    ctx: TaskContext,
    *,
    uav: Position,
    power: Annotated[bool, Flag()] = True,
    size: Annotated[bool, Flag()] = True,
    # None: the library's default set (thzcore.allocate.DEFAULT_SIZES)
    sizes: Annotated[list[int] | None, Maybe(Counts(1, _core.MAX_ELEMENTS))] = None,
    # (0, 1e5] W is the core's own bound on the budget
    total_power_w: Annotated[float | None, Maybe(Real(0.0, 1e5, low_open=True))] = None,
    geometry: GeometryParam = DEFAULT_GEOMETRY,
    rtol: Rtol = None,
    max_evaluations: Annotated[int | None, Maybe(Count(1, _core.ALLOC_MAX_EVALUATIONS))] = None,
) -> dict[str, Any]:
    a = allocate(
        ctx.scenario,
        uav,
        ctx.sbs,
        power,
        size,
        sizes=sizes,
        total_power_w=total_power_w,
        geometry=geometry,
        rtol=rtol,
        max_evaluations=max_evaluations,
    )
    out = a.summary()
    out["alloc_wall_time_s"] = out.pop("wall_time_s")  # the row's own wall_time_s is the task's
    return out


DEFAULT_PILOT = PilotFile()("params.pilot", "default")
"""The shipped pilot, with its digest."""


@functools.lru_cache(maxsize=8)
def _load_pilot(source: str, digest: str) -> Any:
    """The pilot ``source`` whose file has SHA-256 ``digest`` (just checked by the caller),
    loaded once per process rather than once per grid point."""
    from ..pilot import load

    return load(source)


def _pilot_of(canonical: str) -> Any:
    """The pilot a canonical ``params.pilot`` (``SOURCE@sha256:HEX``) names, its digest
    checked again: a worker must fly the weights the row's key names."""
    PilotFile()("params.pilot", canonical)  # raises if the file is no longer the one planned
    source, _, digest = canonical.rpartition(PILOT_DIGEST)
    return _load_pilot(source, digest)


def _flight_fits(scenario: Scenario, params: dict[str, Any], given: frozenset[str]) -> None:
    """The pilot flies this grid point's scenario: as many antenna slots as it was trained
    for, and a flight of at least one control step."""
    if params["flight_s"] < scenario.dt:
        raise ValueError(
            f"params.flight_s = {params['flight_s']} is out of range: allowed [dt = {scenario.dt:g}, 1e5] s"
        )
    source, _, digest = params["pilot"].rpartition(PILOT_DIGEST)
    trained = _load_pilot(source, digest).scenario.m_u
    if scenario.m_u != trained:
        raise ValueError(f"scenario.m_u = {scenario.m_u} is out of range for params.pilot: allowed {trained}")


@task(
    "pilot",
    "a trained pilot flown over the topology from the area centre at rest, judged against the oracle "
    "(thzcore.evaluation)",
    check=_flight_fits,
)
def pilot_hover(
    ctx: TaskContext,
    *,
    pilot: Annotated[str, PilotFile()] = DEFAULT_PILOT,
    refine: Annotated[bool, Flag()] = True,
    flight_s: Annotated[float, Real(0.0, 1e5, low_open=True)] = FLIGHT_S,
) -> dict[str, Any]:
    from ..evaluation import OracleCache, judge_topology

    p = _pilot_of(pilot)
    oracle = OracleCache(ctx.scenario, None, p.geometry).get(0, ctx.sbs)
    j = judge_topology(p, ctx.scenario, ctx.sbs, oracle, with_refinement=refine, flight_s=flight_s)
    return {
        "hover_point": j.hover_point,
        "hover_max": j.hover_outage,
        "oracle_point": oracle["point"],
        "oracle_max": j.oracle_outage,
        "hover_over_oracle": j.ratio,
        "settle_s": j.settle_s,
        "min_time_bound_s": j.bound_s,
        "settle_over_bound": j.settle_ratio,
        "refined_max": j.refined_outage,
        "refined_over_oracle": j.refined_ratio,
        "refined_settle_over_bound": j.refined_settle_ratio,
        "decision_ms_median": j.decision_ms_median,
        "centroid_best_z_over_oracle": j.baselines.get("centroid_best_z"),
    }


@task(
    "train",
    "Algorithm 1 (TD3) on one topology, judged against the oracle (thz train)",
    td3=True,
    check=_start_in_box,
)
def train_algorithm1(
    ctx: TaskContext,
    *,
    seed: Seed = 0,
    start: Annotated[list[float] | None, Maybe(Point(3))] = None,
    oracle: Annotated[bool, Flag()] = True,
) -> dict[str, Any]:
    import numpy as np

    from ..train.paper_run import run_paper

    r = run_paper(
        ctx.scenario,
        ctx.sbs,
        ctx.td3,
        seed=seed,
        run_dir=None,
        start=None if start is None else np.array(start),
        oracle=oracle,
        progress=False,
    )
    out: dict[str, Any] = {
        "hover_point": r["hover_point"],
        "hover_max": r["hover"]["max"],
        "last_waypoint_max": r["last_waypoint_outage"],
        "start_max": r["start_outage"],
        "convergence_episode": r["convergence_episode"],
        "episodes": r["episodes"],
        "trajectory_time_s": r["trajectory_time_s"],
        "min_time_bound_s": r["min_time_bound_s"],
        "path_length_m": r["path_length_m"],
        "episode_rewards": r["episode_rewards"],
    }
    if oracle:
        o = r["oracle"]
        out.update(
            {
                "oracle_point": o["point"],
                "oracle_max": o["max"],
                "hover_over_oracle": o["hover_over_oracle"],
                "last_waypoint_over_oracle": o["last_waypoint_over_oracle"],
            }
        )
        for name, b in r["baselines"].items():
            key = "centroid_best_z" if name == "centroid_best_z" else "centroid_fixed_z"
            out[f"{key}_over_oracle"] = b["over_oracle"]
    return out
