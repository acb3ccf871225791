"""The calculator commands: ``thz outage``, ``thz map`` and ``thz optimum``."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from .._extras import require
from ..allocate import DEFAULT_SIZES, Allocation, allocate
from ..channel import link_budget, sinr
from ..joint import DEFAULT_JOINT_GRID_XY, DEFAULT_JOINT_GRID_Z, JointOptimumResult, joint_optimum
from ..maps import DEFAULT_CHUNK, altitude_profile, outage_map
from ..optimum import (
    DEFAULT_FINAL_SAMPLES,
    DEFAULT_FIXED_Z,
    DEFAULT_GRID_XY,
    DEFAULT_GRID_Z,
    DEFAULT_REFINE_STARTS,
    DEFAULT_SEARCH_SAMPLES,
    optimum,
)
from ..outage import DEFAULT_METHOD, DEFAULT_SAMPLES, METHODS, fluctuation_samples, outage
from ..scenario import Scenario
from ..topology_io import parse_int
from .common import (
    FLOAT,
    GROUND,
    INT,
    POINT,
    PROG,
    CliError,
    Default,
    add_progress_option,
    argtype,
    emit_json,
    fmt_point,
    geometry_from_args,
    given,
    progress_enabled,
    refuse_samples_with_quadrature,
    sbs_from_args,
    scenario_from_args,
)

SUMMARY = "outage calculator, outage maps, optimal hover point"

MEDIAN_SINR_MAX_DRAWS = 100_000
"""Cap on the fluctuation draws behind the table's median SINR (memory: draws x links floats)."""


def _add_method(p: argparse.ArgumentParser, what: str = "outage estimator") -> None:
    p.add_argument("--method", choices=METHODS, default=DEFAULT_METHOD, help=f"{what} (default %(default)s)")


# -- --allocate ---------------------------------------------------------------------------------

ALLOCATE_LEVERS = ("power", "size")


def _levers(text: str) -> tuple[bool, bool]:
    """``power``, ``size`` or ``power,size`` as (power, size)."""
    parts = [t.strip() for t in text.split(",") if t.strip()]
    bad = [t for t in parts if t not in ALLOCATE_LEVERS]
    if bad or not parts:
        raise ValueError(f"{text!r} is not a list of {' / '.join(ALLOCATE_LEVERS)} (e.g. power,size)")
    return "power" in parts, "size" in parts


def _sizes(text: str) -> tuple[int, ...]:
    """Array sizes: ``8-32``, ``8,12,16`` or a mix such as ``8-12,16,20``."""
    out: list[int] = []
    for part in text.split(","):
        lo, sep, hi = part.partition("-")
        a = parse_int(lo)
        b = parse_int(hi) if sep else a
        if b < a:
            raise ValueError(f"{part!r} is an empty range")
        out.extend(range(a, b + 1))
    return tuple(out)


def _add_allocation(p: argparse.ArgumentParser, what: str) -> None:
    g = p.add_argument_group("allocation (thzcore.allocate)")
    g.add_argument(
        "--allocate",
        type=argtype(_levers, "power,size"),
        metavar="power,size",
        help=f"{what}: per-antenna powers in (0, pt_w] and/or array sizes from --sizes",
    )
    g.add_argument(
        "--sizes",
        type=argtype(_sizes, "sizes"),
        default=Default(DEFAULT_SIZES),
        metavar="N-M|N,M,..",
        help=f"allowed UAV array sizes (default {DEFAULT_SIZES[0]}-{DEFAULT_SIZES[-1]})",
    )
    g.add_argument("--total-power-w", type=FLOAT, metavar="W", help="total power budget sum P_t,i <= W (default none)")


def _refuse_allocation_options_unused(args: argparse.Namespace) -> None:
    """--sizes and --total-power-w act only on the lever they belong to: refused without it,
    before any work (a long `thz optimum` would otherwise end without the asked allocation)."""
    power, size = args.allocate if args.allocate else (False, False)
    if given(args, "sizes") and not size:
        raise CliError("--sizes sets the array sizes the allocation searches: it needs --allocate size (or power,size)")
    if args.total_power_w is not None and not power:
        raise CliError("--total-power-w budgets the allocated powers: it needs --allocate power (or power,size)")
    for dest in ("joint_grid_xy", "joint_grid_z"):
        if hasattr(args, dest) and given(args, dest) and not args.allocate:
            raise CliError(f"--{dest.replace('_', '-')} sets the grid of the --allocate search: it needs --allocate")


def _allocation_kwargs(args: argparse.Namespace) -> dict[str, Any]:
    power, size = args.allocate
    sizes = list(args.sizes) if size else None
    return {"power": power, "size": size, "sizes": sizes, "total_power_w": args.total_power_w}


def _levers_text(a: Allocation) -> str:
    return ", ".join(name for name, on in (("power", a.power), ("size", a.size)) if on)


def _print_allocation(a: Allocation, sbs: np.ndarray, p_out_th: float) -> None:
    bound = "no lower bound" if a.lower_bound is None else f"certified lower bound {a.lower_bound:.4e}"
    gap = "" if a.gap is None else f", gap {a.gap:.1e}"
    print(
        f"allocation ({_levers_text(a)}): deterministic quadrature objective (rtol {a.rtol:g}); "
        f"stopped: {a.stop} ({bound}{gap}); {a.evaluations} all-link + {a.link_evaluations} single-link "
        f"evaluations, {a.wall_time_s * 1e3:.0f} ms"
    )
    print(f"{'link':>4} {'antenna':>7} {'P_t [mW]':>9} {'N_u':>4} {'P_out before':>12} {'P_out after':>12}")
    for i in range(len(sbs)):
        print(
            f"{i:>4} {int(a.antennas[i]):>7} {a.pt_w[i] * 1e3:>9.4f} {int(a.n_uav[i]):>4} "
            f"{a.before.per_link[i]:>12.4e} {a.after.per_link[i]:>12.4e}"
        )
    print(
        f"max outage {a.max_before:.4e} -> {a.max:.4e} ({-100 * a.improvement:+.1f} %); QoS (every P_out,i < "
        f"{p_out_th:g}) {'met' if a.before.qos else 'NOT met'} -> {'met' if a.qos else 'NOT met'}"
    )
    if a.power:
        print("links below P_max hold the least power that keeps them at the max (outage balancing)")


def register(sub: Any, common: argparse.ArgumentParser) -> None:
    """Adds ``outage``, ``map`` and ``optimum`` to the ``thz`` subparsers."""
    p = sub.add_parser(
        "outage",
        parents=[common],
        help="outage of every link for one UAV position",
        description="Outage probability of every link for one UAV position.",
    )
    p.add_argument("--uav", type=POINT, required=True, metavar="X,Y,Z", help="UAV position, m")
    p.add_argument(
        "--samples",
        type=INT,
        default=Default(DEFAULT_SAMPLES),
        help=f"Monte Carlo draws with --method mc (default {DEFAULT_SAMPLES})",
    )
    _add_method(p)
    _add_allocation(p, "also choose")
    p.set_defaults(func=cmd_outage)

    p = sub.add_parser(
        "map",
        parents=[common],
        help="network outage over an x-y grid (PNG, npz, CSV)",
        description="Network outage max_i P_out,i over an x-y grid; optional altitude profile.",
    )
    zg = p.add_mutually_exclusive_group()
    zg.add_argument("--z", type=FLOAT, metavar="Z", help="map at this altitude, m (within [h_min, h_max])")
    zg.add_argument("--best-z", action="store_true", help="each cell takes the best of --nz altitudes")
    p.add_argument("--nx", type=INT, default=31, help="grid points per side over [0, W] (default 31)")
    p.add_argument("--nz", type=INT, default=11, help="altitudes over [h_min, h_max] for --best-z (default 11)")
    p.add_argument(
        "--samples", type=INT, default=Default(4096), help="draws per grid point with --method mc (default 4096)"
    )
    p.add_argument(
        "--chunk", type=INT, default=DEFAULT_CHUNK, help=f"positions per core call (default {DEFAULT_CHUNK})"
    )
    p.add_argument("--out-dir", default="out", help="directory of the outputs (default out/)")
    p.add_argument("--name", default="map", help="file name stem of the outputs (default map)")
    p.add_argument("--png", help="heat map path (default OUT_DIR/NAME.png)")
    p.add_argument("--npz", help="grid arrays path (default OUT_DIR/NAME.npz)")
    p.add_argument("--csv", help="grid table path (default OUT_DIR/NAME.csv)")
    p.add_argument(
        "--altitude-profile",
        type=GROUND,
        metavar="X,Y",
        help="also plot max outage vs z above this point (OUT_DIR/NAME_profile.png/.csv)",
    )
    p.add_argument("--profile-nz", type=INT, default=101, help="altitudes of the profile (default 101)")
    p.add_argument("--mark-optimum", action="store_true", help="run `thz optimum` (defaults) and mark its point")
    _add_method(p)
    add_progress_option(p)
    p.set_defaults(func=cmd_map)

    p = sub.add_parser(
        "optimum",
        parents=[common],
        help="best hover point, baselines, minimum flight time",
        description="Hover point minimising max_i P_out,i over [0, W]^2 x [h_min, h_max].",
    )
    p.add_argument(
        "--start",
        type=POINT,
        metavar="X,Y,Z",
        help="start of the minimum-time flight, m (default: area centre at h_min)",
    )
    p.add_argument(
        "--grid-xy", type=INT, default=DEFAULT_GRID_XY, help=f"coarse grid points per side (default {DEFAULT_GRID_XY})"
    )
    p.add_argument(
        "--grid-z", type=INT, default=DEFAULT_GRID_Z, help=f"coarse grid altitudes (default {DEFAULT_GRID_Z})"
    )
    p.add_argument(
        "--samples",
        type=INT,
        default=Default(DEFAULT_SEARCH_SAMPLES),
        help=f"draws per candidate in the search with --method mc (default {DEFAULT_SEARCH_SAMPLES})",
    )
    p.add_argument(
        "--final-samples",
        type=INT,
        default=Default(DEFAULT_FINAL_SAMPLES),
        help=f"draws of the final evaluation with --method mc (default {DEFAULT_FINAL_SAMPLES})",
    )
    p.add_argument("--final-seed", type=INT, help="seed of the final evaluation (default SEED + 1)")
    p.add_argument(
        "--refine-starts",
        type=INT,
        default=DEFAULT_REFINE_STARTS,
        help=f"grid points the refinement starts from (default {DEFAULT_REFINE_STARTS})",
    )
    _add_method(p, "outage estimator of search and final evaluation")
    p.add_argument(
        "--fixed-z",
        type=FLOAT,
        default=DEFAULT_FIXED_Z,
        help=f"altitude of the fixed-altitude centroid baseline, m (default {DEFAULT_FIXED_Z:g})",
    )
    _add_allocation(
        p,
        "also search the hover point with the allocation solved at every candidate (quadrature objective) "
        "and compare with the position-only optimum",
    )
    p.add_argument(
        "--joint-grid-xy",
        type=INT,
        default=Default(DEFAULT_JOINT_GRID_XY),
        help=f"coarse grid points per side of the --allocate search (default {DEFAULT_JOINT_GRID_XY})",
    )
    p.add_argument(
        "--joint-grid-z",
        type=INT,
        default=Default(DEFAULT_JOINT_GRID_Z),
        help=f"coarse grid altitudes of the --allocate search (default {DEFAULT_JOINT_GRID_Z})",
    )
    add_progress_option(p)
    p.set_defaults(func=cmd_optimum)


# -- thz outage -----------------------------------------------------------------------------


def _warn_outside_flight_box(scenario: Scenario, uav: np.ndarray) -> bool:
    """The calculator computes any UAV position above the ground; one outside the flight
    box (which the environments and ``thz optimum`` refuse) gets a warning once it has
    been computed. True if inside."""
    w = scenario.area_m
    inside = bool(0.0 <= uav[0] <= w and 0.0 <= uav[1] <= w and scenario.h_min <= uav[2] <= scenario.h_max)
    if not inside:
        print(
            f"{PROG}: warning: the UAV at {fmt_point(uav)} m is outside the flight box [0, {w:g}]^2 x "
            f"[h_min, h_max] = [{scenario.h_min:g}, {scenario.h_max:g}] m; computed anyway",
            file=sys.stderr,
        )
    return inside


def cmd_outage(args: argparse.Namespace) -> int:
    refuse_samples_with_quadrature(args, args.method, "samples")
    _refuse_allocation_options_unused(args)
    geometry = geometry_from_args(args)
    scenario = scenario_from_args(args)
    sbs = sbs_from_args(args, scenario)
    uav = np.array(args.uav)
    res = outage(scenario, uav, sbs, args.samples, args.seed, geometry, method=args.method)
    in_box = _warn_outside_flight_box(scenario, uav)
    alloc = allocate(scenario, uav, sbs, geometry=geometry, **_allocation_kwargs(args)) if args.allocate else None
    lb = link_budget(scenario, uav, sbs)
    # The median is taken over the fluctuation draws of the same seed, given LoS (NLoS is a
    # separate, analytically mixed state, so the conditional median is the informative one).
    n_med = min(args.samples, MEDIAN_SINR_MAX_DRAWS)
    tx, ty = fluctuation_samples(scenario, n_med, args.seed)
    with np.errstate(divide="ignore"):
        med_db = 10.0 * np.log10(np.median(sinr(scenario, uav, sbs, tx, ty, geometry, los=True), axis=0))
    if args.json:
        out = {
            "command": "outage",
            **res.to_dict(),
            "p_out_th": scenario.p_out_th,
            "distance_m": lb.distance_m.tolist(),
            "elevation_deg": lb.elevation_deg.tolist(),
            "median_sinr_db_given_los": [v if np.isfinite(v) else None for v in med_db.tolist()],
            "median_sinr_draws": n_med,
            "uav": uav.tolist(),
            "uav_in_flight_box": in_box,
            "sbs": sbs.tolist(),
            "scenario": scenario.to_dict(),
        }
        if alloc is not None:
            out["allocation"] = alloc.to_dict()
        emit_json(out)
        return 0
    if res.method == "mc":
        how, err = f"{res.samples} Monte Carlo draws, seed {res.seed}; +- is the standard error", "+- stderr"
    else:  # a deterministic estimator: `samples` counts SINR evaluations, `stderr` is its error estimate
        how, err = f"{res.samples} SINR evaluations; +- is the estimator's error estimate", "+- error"
    print(f"UAV at {fmt_point(uav)} m, {len(sbs)} SBS(s); geometry {res.geometry}, method {res.method}: {how}")
    print(
        f"median SINR: over {n_med} fluctuation draws given LoS (seed {args.seed}); P_out mixes in P_NLoS analytically"
    )
    print(
        f"{'link':>4} {'x [m]':>8} {'y [m]':>8} {'dist [m]':>9} {'elev [deg]':>10} {'P_LoS':>7} "
        f"{'med SINR|LoS [dB]':>17} {'P_out':>10} {err:>9}"
    )
    for i in range(len(sbs)):
        print(
            f"{i:>4} {sbs[i, 0]:>8.2f} {sbs[i, 1]:>8.2f} {lb.distance_m[i]:>9.2f} {lb.elevation_deg[i]:>10.2f} "
            f"{res.p_los[i]:>7.4f} {med_db[i]:>17.2f} {res.per_link[i]:>10.4e} {res.stderr[i]:>9.2e}"
        )
    print(f"network outage max_i P_out,i = {res.max:.4e} +- {res.stderr[res.argmax]:.2e} (link {res.argmax})")
    failing = [i for i in range(len(sbs)) if not res.per_link[i] < scenario.p_out_th]
    verdict = "met" if res.qos else "NOT met (links " + ", ".join(map(str, failing)) + ")"
    print(f"QoS P_out,i < P_out,th = {scenario.p_out_th:g} for every link: {verdict}")
    if alloc is not None:
        _print_allocation(alloc, sbs, scenario.p_out_th)
    return 0


# -- thz map --------------------------------------------------------------------------------


def cmd_map(args: argparse.Namespace) -> int:
    refuse_samples_with_quadrature(args, args.method, "samples")
    require("matplotlib", "plot")  # before the grid is computed, not after
    geometry = geometry_from_args(args)
    scenario = scenario_from_args(args)
    sbs = sbs_from_args(args, scenario)
    do_map = args.z is not None or args.best_z
    if not do_map and args.altitude_profile is None:
        raise CliError("give --z Z or --best-z for the map (or --altitude-profile X,Y for a profile only)")
    out_dir = Path(args.out_dir)
    t0 = time.perf_counter()
    summary: dict[str, Any] = {
        "command": "map",
        "samples": args.samples,
        "seed": args.seed,
        "geometry": geometry,
        "sbs": sbs.tolist(),
        "scenario": scenario.to_dict(),
        "files": {},
    }
    lines = []
    if do_map:
        m = outage_map(
            scenario,
            sbs,
            z=args.z,
            nx=args.nx,
            nz=args.nz,
            samples=args.samples,
            seed=args.seed,
            geometry=geometry,
            chunk=args.chunk,
            progress=progress_enabled(args),
            method=args.method,
        )
        opt_point = None
        if args.mark_optimum:
            opt = optimum(
                scenario, sbs, seed=args.seed, geometry=geometry, progress=progress_enabled(args), method=args.method
            )
            opt_point = opt.point.tolist()
            summary["optimum"] = {"point": opt_point, "max": opt.max, "max_stderr": opt.max_stderr}
        out_dir.mkdir(parents=True, exist_ok=True)
        png = Path(args.png) if args.png else out_dir / f"{args.name}.png"
        npz = Path(args.npz) if args.npz else out_dir / f"{args.name}.npz"
        csv_path = Path(args.csv) if args.csv else out_dir / f"{args.name}.csv"
        m.plot(png, optimum_point=opt_point)
        m.save_npz(npz)
        m.save_csv(csv_path)
        cell = m.optimum_cell()
        summary.update(
            {
                "mode": m.mode,
                "nx": len(m.xs),
                "zs": m.zs.tolist(),
                "optimum_cell": cell,
                "max_range": [float(m.max.min()), float(m.max.max())],
            }
        )
        summary["files"].update({"png": str(png), "npz": str(npz), "csv": str(csv_path)})
        z_text = f"z = {m.zs[0]:g} m" if m.mode == "fixed" else f"best of {len(m.zs)} altitudes per cell"
        lines += [
            f"outage map: {len(m.xs)} x {len(m.ys)} grid over [0, {scenario.area_m:g}] m, {z_text}, "
            f"{m.samples} draws, seed {m.seed}, geometry {m.geometry}",
            f"best cell: {fmt_point(cell['point'])} m, max outage {cell['max']:.4e} +- {cell['max_stderr']:.1e}; "
            f"worst cell {float(m.max.max()):.4e}",
        ]
        if opt_point is not None:
            lines.append(
                f"optimum (thz optimum): {fmt_point(opt_point)} m, max outage "
                f"{summary['optimum']['max']:.4e} +- {summary['optimum']['max_stderr']:.1e}"
            )
        lines.append(f"wrote {png}, {npz}, {csv_path}")
    if args.altitude_profile is not None:
        prof = altitude_profile(
            scenario,
            sbs,
            args.altitude_profile,
            nz=args.profile_nz,
            samples=args.samples,
            seed=args.seed,
            geometry=geometry,
            method=args.method,
        )
        out_dir.mkdir(parents=True, exist_ok=True)
        ppng, pcsv = out_dir / f"{args.name}_profile.png", out_dir / f"{args.name}_profile.csv"
        prof.plot(ppng)
        prof.save_csv(pcsv)
        best = prof.best()
        summary["profile"] = {
            "xy": list(prof.xy),
            "zs": prof.zs.tolist(),
            "max": prof.max.tolist(),
            "max_stderr": prof.max_stderr.tolist(),
            "best": best,
        }
        summary["files"].update({"profile_png": str(ppng), "profile_csv": str(pcsv)})
        lines += [
            f"altitude profile above ({prof.xy[0]:g}, {prof.xy[1]:g}) m: best z = {best['z']:.1f} m, "
            f"max outage {best['max']:.4e} +- {best['max_stderr']:.1e}",
            f"wrote {ppng}, {pcsv}",
        ]
    summary["wall_time_s"] = time.perf_counter() - t0
    if args.json:
        emit_json(summary)
    else:
        print("\n".join(lines + [f"wall time {summary['wall_time_s']:.2f} s"]))
    return 0


# -- thz optimum ----------------------------------------------------------------------------


def cmd_optimum(args: argparse.Namespace) -> int:
    refuse_samples_with_quadrature(args, args.method, "samples", "final_samples")
    _refuse_allocation_options_unused(args)
    geometry = geometry_from_args(args)
    scenario = scenario_from_args(args)
    sbs = sbs_from_args(args, scenario)
    r = optimum(
        scenario,
        sbs,
        start=args.start,
        seed=args.seed,
        geometry=geometry,
        grid_xy=args.grid_xy,
        grid_z=args.grid_z,
        search_samples=args.samples,
        final_samples=args.final_samples,
        final_seed=args.final_seed,
        refine_starts=args.refine_starts,
        fixed_z=args.fixed_z,
        progress=progress_enabled(args),
        method=args.method,
    )
    joint = None
    if args.allocate:
        joint = joint_optimum(
            scenario,
            sbs,
            geometry=geometry,
            grid_xy=args.joint_grid_xy,
            grid_z=args.joint_grid_z,
            progress=progress_enabled(args),
            position_only=r,
            **_allocation_kwargs(args),
        )
    if args.json:
        out = {
            "command": "optimum",
            **r.to_dict(),
            "p_out_th": scenario.p_out_th,
            "sbs": sbs.tolist(),
            "scenario": scenario.to_dict(),
        }
        if joint is not None:
            out["joint"] = joint.to_dict()
        emit_json(out)
        return 0
    g, ref, f = r.grid, r.refinement, r.flight
    print(f"{len(sbs)} SBS(s), geometry {r.geometry}")
    print(
        f"search: grid {g['shape'][0]} x {g['shape'][1]} x {g['shape'][2]} = {g['points']} points "
        f"(spacing {', '.join(f'{s:g}' for s in g['spacing_m'])} m), then compass search from "
        f"{len(ref['starts'])} starts ({ref['iterations']} iterations, {ref['evaluations']} evaluations in total); "
        + (
            f"{r.search_samples} draws, seed {r.search_seed} at every candidate"
            if r.method == "mc"
            else "deterministic quadrature at every candidate"
        )
    )
    print(
        f"optimum hover point: {fmt_point(r.point)} m (refined from {r.chosen_from}; "
        f"best grid point {fmt_point(g['best_point'])} m at {g['best_value']:.4e})"
    )
    if r.method == "mc":
        print(f"final evaluation: {r.samples} draws, seed {r.seed} (independent of the search)")
    else:
        print("final evaluation: quadrature (+- is its error estimate)")
    print(f"{'link':>4} {'x [m]':>8} {'y [m]':>8} {'P_LoS':>7} {'P_out':>10} {'+- stderr':>9}")
    for i in range(len(sbs)):
        print(
            f"{i:>4} {sbs[i, 0]:>8.2f} {sbs[i, 1]:>8.2f} {r.p_los[i]:>7.4f} {r.per_link[i]:>10.4e} {r.stderr[i]:>9.2e}"
        )
    print(
        f"network outage max_i P_out,i = {r.max:.4e} +- {r.max_stderr:.2e} (link {r.argmax}); "
        f"QoS (every P_out,i < {scenario.p_out_th:g}): {'met' if r.qos else 'NOT met'}"
    )
    print("baselines (same final draws):")
    for b in r.baselines:
        print(f"  {b.name:<16} {fmt_point(b.point)} m: {b.max:.4e} +- {b.max_stderr:.2e}  ({b.description})")
    for note in ref["baselines_omitted"]:
        print(f"  omitted: {note}")
    if ref["switched_on_final"]:
        print(
            f"note: the final draws preferred {ref['switched_on_final']['to']} over "
            f"{ref['switched_on_final']['from']} by more than 2 standard errors"
        )
    where = "area centre at h_min (default)" if r.start_is_default else "given start"
    kind = "never reaches v_max" if f.triangular else f"cruise {f.phases[1].duration_s:.2f} s at v_max"
    budget = 0.5 * (scenario.t_min + scenario.t_max)
    print(
        f"minimum-time flight from {fmt_point(r.start)} m ({where}): {f.distance_m:.2f} m in "
        f"{f.total_time_s:.2f} s (accelerate {f.phases[0].duration_s:.2f} s, {kind}, brake "
        f"{f.phases[2].duration_s:.2f} s; peak {f.peak_speed:.2f} m/s); "
        f"{'within' if f.total_time_s <= budget else 'OVER'} (T_min + T_max)/2 = {budget:g} s"
    )
    print(
        f"wall time {r.timing_s['total']:.2f} s (grid {r.timing_s['grid']:.2f}, refine {r.timing_s['refine']:.2f}, "
        f"final {r.timing_s['final']:.2f})"
    )
    if joint is not None:
        _print_joint(joint, sbs, scenario.p_out_th)
    return 0


def _print_joint(j: JointOptimumResult, sbs: np.ndarray, p_out_th: float) -> None:
    s = j.search
    print(
        f"joint optimum (hover point + {_levers_text(j.allocation)}): grid {s['grid'][0]} x {s['grid'][1]} x "
        f"{s['grid'][2]}, compass search from {len(s['starts'])} starts (one at the position-only optimum), "
        f"{s['allocations']} allocations, {j.timing_s['total']:.1f} s"
    )
    print(f"  joint hover point {fmt_point(j.point)} m (refined from {s['chosen_from']})")
    _print_allocation(j.allocation, sbs, p_out_th)
    print("max outage, quadrature at its default tolerance:")
    print(f"  position only      {fmt_point(j.position_only.point)} m: {j.max_position_only:.4e}")
    print(
        f"  + allocation there {fmt_point(j.position_only.point)} m: {j.max_allocated_at_position_only:.4e} "
        f"({-100 * j.improvement_at_position_only:+.1f} %)"
    )
    print(f"  joint              {fmt_point(j.point)} m: {j.max:.4e} ({-100 * j.improvement:+.1f} %)")
