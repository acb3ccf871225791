"""The ``thz`` command line: ``thz outage``, ``thz map``, ``thz optimum``, ``thz train``, ``thz fly``.

Every Scenario field is an option (``--gamma-th-db 3``; per-antenna fields take
``20`` or ``20,20,24``; ``--nlos-loss-db blocked|<dB>``), applied on top of
``--scenario file.toml`` when given. Any bad input ends with exit status 2 and
one line ``thz: error: ...`` on stderr, never a traceback.
"""

from __future__ import annotations

import argparse
import ast
import inspect
import json
import sys
import time
from pathlib import Path
from typing import Optional, Sequence

import numpy as np

from .channel import GEOMETRIES, link_budget, sinr
from .maps import DEFAULT_CHUNK, altitude_profile, outage_map
from .optimum import (
    DEFAULT_FINAL_SAMPLES,
    DEFAULT_FIXED_Z,
    DEFAULT_GRID_XY,
    DEFAULT_GRID_Z,
    DEFAULT_REFINE_STARTS,
    DEFAULT_SEARCH_SAMPLES,
    optimum,
)
from .outage import DEFAULT_SAMPLES, METHODS, fluctuation_samples, outage
from .scenario import Scenario
from .topology_io import parse_float, parse_int, parse_point, resolve_sbs

PROG = "thz"
MEDIAN_SINR_MAX_DRAWS = 100_000
"""Cap on the fluctuation draws behind the table's median SINR (memory: draws x links floats)."""


class CliError(Exception):
    """A usage error; reported as one line and exit status 2."""


class _Parser(argparse.ArgumentParser):
    """argparse that raises instead of printing usage and exiting, so main() owns the message."""

    def error(self, message: str):  # type: ignore[override]
        raise CliError(message)


# -- option types ------------------------------------------------------------------------


def _argtype(fn, name: str):
    """Wraps a parser so argparse reports our message (ArgumentTypeError) instead of its own."""

    def parse(text: str):
        try:
            return fn(text)
        except ValueError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None

    parse.__name__ = name
    return parse


def _per_antenna(cast):
    def parse(text: str):
        parts = text.split(",")
        values = tuple(cast(p) for p in parts)
        return values[0] if len(values) == 1 else values

    return parse


def _nlos(text: str):
    if text.strip().lower() == "blocked":
        return None
    try:
        return parse_float(text)
    except ValueError:
        raise ValueError(f"{text!r} is neither a number of dB nor 'blocked'") from None


def _field_docs() -> dict:
    """The attribute docstrings of Scenario's fields (for --help), read from its source."""
    try:
        tree = ast.parse(inspect.getsource(Scenario))
    except (OSError, TypeError, SyntaxError):  # no source (frozen install): help without docs
        return {}
    body = tree.body[0].body
    docs = {}
    for a, b in zip(body, body[1:]):
        if (
            isinstance(a, ast.AnnAssign)
            and isinstance(a.target, ast.Name)
            and isinstance(b, ast.Expr)
            and isinstance(getattr(b, "value", None), ast.Constant)
            and isinstance(b.value.value, str)
        ):
            docs[a.target.id] = b.value.value.strip()
    return docs


def _field_parser(field) -> tuple:
    """(type function, metavar) of the option for one Scenario field."""
    annot = str(field.type)
    if field.name == "nlos_loss_db":
        return _argtype(_nlos, "dB|blocked"), "DB|blocked"
    if "PerAntennaInt" in annot:
        return _argtype(_per_antenna(parse_int), "ints"), "N[,N...]"
    if "PerAntennaFloat" in annot:
        return _argtype(_per_antenna(parse_float), "floats"), "X[,X...]"
    if annot == "int":
        return _argtype(parse_int, "int"), "N"
    return _argtype(parse_float, "float"), "X"


def _count(text: str) -> int:
    return parse_int(text)


# -- parser ------------------------------------------------------------------------------


def _common_parent() -> argparse.ArgumentParser:
    p = _Parser(add_help=False)
    sc = p.add_argument_group("scenario (any field of thzcore.Scenario; options override --scenario)")
    sc.add_argument("--scenario", metavar="FILE.toml", help="read Scenario fields from a TOML file")
    docs = _field_docs()
    for f in Scenario.fields():
        typ, metavar = _field_parser(f)
        default = "blocked" if f.name == "nlos_loss_db" and f.default is None else f.default
        sc.add_argument(
            "--" + f.name.replace("_", "-"),
            dest="scn_" + f.name,
            type=typ,
            metavar=metavar,
            default=argparse.SUPPRESS,
            help=f"{docs.get(f.name, f.name)} (default {default})".replace("%", "%%"),
        )
    topo = p.add_argument_group("topology (exactly one of --sbs, --sbs-file, --random)")
    topo.add_argument("--sbs", action="append", metavar="X,Y", help="an SBS ground position in m (repeat per SBS)")
    topo.add_argument("--sbs-file", metavar="FILE.csv", help="CSV file with header x,y and one SBS per row")
    topo.add_argument(
        "--random",
        type=_argtype(_count, "int"),
        metavar="M",
        help="M SBSs uniform in the area (thzcore.random_topology)",
    )
    topo.add_argument(
        "--topology-seed",
        type=_argtype(_count, "int"),
        metavar="S",
        help="seed of --random (default: the value of --seed)",
    )
    mc = p.add_argument_group("estimation")
    mc.add_argument(
        "--seed",
        type=_argtype(_count, "int"),
        default=0,
        metavar="S",
        help="Monte Carlo seed (default 0); also the --random topology seed unless --topology-seed",
    )
    mc.add_argument("--geometry", choices=GEOMETRIES, default="exact3d", help="geometry model (default exact3d)")
    mc.add_argument("--json", action="store_true", help="print one JSON object instead of a table")
    return p


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog=PROG,
        description="THz UAV fronthaul: outage calculator, outage maps, optimal hover point, "
        "TD3 training (Algorithm 1) and the dynamic network.",
    )
    sub = parser.add_subparsers(dest="command", metavar="{outage,map,optimum,train,fly}", parser_class=_Parser)
    sub.required = True
    common = _common_parent()
    point = _argtype(lambda t: parse_point(t, 3), "point")
    ground = _argtype(lambda t: parse_point(t, 2), "xy")
    num = _argtype(parse_float, "float")
    cnt = _argtype(_count, "int")

    p = sub.add_parser(
        "outage",
        parents=[common],
        help="outage of every link for one UAV position",
        description="Outage probability of every link for one UAV position.",
    )
    p.add_argument("--uav", type=point, required=True, metavar="X,Y,Z", help="UAV position, m")
    p.add_argument(
        "--samples", type=cnt, default=DEFAULT_SAMPLES, help=f"Monte Carlo draws (default {DEFAULT_SAMPLES})"
    )
    p.add_argument("--method", choices=METHODS, default=METHODS[0], help="outage estimator (default %(default)s)")
    p.set_defaults(func=cmd_outage)

    p = sub.add_parser(
        "map",
        parents=[common],
        help="network outage over an x-y grid (PNG, npz, CSV)",
        description="Network outage max_i P_out,i over an x-y grid; optional altitude profile.",
    )
    zg = p.add_mutually_exclusive_group()
    zg.add_argument("--z", type=num, metavar="Z", help="map at this altitude, m (within [h_min, h_max])")
    zg.add_argument("--best-z", action="store_true", help="each cell takes the best of --nz altitudes")
    p.add_argument("--nx", type=cnt, default=31, help="grid points per side over [0, W] (default 31)")
    p.add_argument("--nz", type=cnt, default=11, help="altitudes over [h_min, h_max] for --best-z (default 11)")
    p.add_argument("--samples", type=cnt, default=4096, help="draws per grid point (default 4096)")
    p.add_argument(
        "--chunk", type=cnt, default=DEFAULT_CHUNK, help=f"positions per core call (default {DEFAULT_CHUNK})"
    )
    p.add_argument("--out-dir", default="out", help="directory of the outputs (default out/)")
    p.add_argument("--name", default="map", help="file name stem of the outputs (default map)")
    p.add_argument("--png", help="heat map path (default OUT_DIR/NAME.png)")
    p.add_argument("--npz", help="grid arrays path (default OUT_DIR/NAME.npz)")
    p.add_argument("--csv", help="grid table path (default OUT_DIR/NAME.csv)")
    p.add_argument(
        "--altitude-profile",
        type=ground,
        metavar="X,Y",
        help="also plot max outage vs z above this point (OUT_DIR/NAME_profile.png/.csv)",
    )
    p.add_argument("--profile-nz", type=cnt, default=101, help="altitudes of the profile (default 101)")
    p.add_argument("--mark-optimum", action="store_true", help="run `thz optimum` (defaults) and mark its point")
    p.add_argument("--method", choices=METHODS, default=METHODS[0], help="outage estimator (default %(default)s)")
    p.add_argument(
        "--progress",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="progress bar on stderr (default: when stderr is a terminal)",
    )
    p.set_defaults(func=cmd_map)

    p = sub.add_parser(
        "optimum",
        parents=[common],
        help="best hover point, baselines, minimum flight time",
        description="Hover point minimising max_i P_out,i over [0, W]^2 x [h_min, h_max].",
    )
    p.add_argument(
        "--start",
        type=point,
        metavar="X,Y,Z",
        help="start of the minimum-time flight, m (default: area centre at h_min)",
    )
    p.add_argument(
        "--grid-xy", type=cnt, default=DEFAULT_GRID_XY, help=f"coarse grid points per side (default {DEFAULT_GRID_XY})"
    )
    p.add_argument(
        "--grid-z", type=cnt, default=DEFAULT_GRID_Z, help=f"coarse grid altitudes (default {DEFAULT_GRID_Z})"
    )
    p.add_argument(
        "--samples",
        type=cnt,
        default=DEFAULT_SEARCH_SAMPLES,
        help=f"draws per candidate in the search (default {DEFAULT_SEARCH_SAMPLES})",
    )
    p.add_argument(
        "--final-samples",
        type=cnt,
        default=DEFAULT_FINAL_SAMPLES,
        help=f"draws of the final evaluation (default {DEFAULT_FINAL_SAMPLES})",
    )
    p.add_argument("--final-seed", type=cnt, help="seed of the final evaluation (default SEED + 1)")
    p.add_argument(
        "--refine-starts",
        type=cnt,
        default=DEFAULT_REFINE_STARTS,
        help=f"grid points the refinement starts from (default {DEFAULT_REFINE_STARTS})",
    )
    p.add_argument(
        "--method",
        choices=METHODS,
        default=METHODS[0],
        help="outage estimator of search and final evaluation (default %(default)s)",
    )
    p.add_argument(
        "--fixed-z",
        type=num,
        default=DEFAULT_FIXED_Z,
        help=f"altitude of the fixed-altitude centroid baseline, m (default {DEFAULT_FIXED_Z:g})",
    )
    p.add_argument(
        "--progress",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="progress bar on stderr (default: when stderr is a terminal)",
    )
    p.set_defaults(func=cmd_optimum)

    # Training needs the `train` extra, imported only when `thz train` / `thz fly` runs.
    from .train.commands import add_parsers as add_train_parsers

    add_train_parsers(sub, common, _argtype, point)
    return parser


# -- shared input handling -------------------------------------------------------------------


def scenario_from_args(args) -> Scenario:
    """The TOML file's scenario (or the defaults) with every given field option applied."""
    base = Scenario()
    if args.scenario:
        try:
            base = Scenario.from_toml(args.scenario)
        except ValueError as exc:  # TOML syntax, unknown or out-of-range field: say which file
            raise ValueError(f"{args.scenario}: {exc}") from None
    changes = {k[4:]: v for k, v in vars(args).items() if k.startswith("scn_")}
    return base.replace(**changes) if changes else base


def sbs_from_args(args, scenario: Scenario) -> np.ndarray:
    seed = args.topology_seed if args.topology_seed is not None else args.seed
    return resolve_sbs(scenario, args.sbs, args.sbs_file, args.random, seed)


def _emit_json(obj: dict) -> None:
    print(json.dumps(obj, indent=2, allow_nan=False))


def _fmt_point(p) -> str:
    return "(" + ", ".join(f"{float(v):.2f}" for v in p) + ")"


def _progress(args) -> bool:
    return sys.stderr.isatty() if args.progress is None else bool(args.progress)


# -- thz outage -----------------------------------------------------------------------------


def cmd_outage(args) -> int:
    scenario = scenario_from_args(args)
    sbs = sbs_from_args(args, scenario)
    uav = np.array(args.uav)
    res = outage(scenario, uav, sbs, args.samples, args.seed, args.geometry, method=args.method)
    lb = link_budget(scenario, uav, sbs)
    # The median is taken over the fluctuation draws of the same seed, given LoS (NLoS is a
    # separate, analytically mixed state, so the conditional median is the informative one).
    n_med = min(args.samples, MEDIAN_SINR_MAX_DRAWS)
    tx, ty = fluctuation_samples(scenario, n_med, args.seed)
    with np.errstate(divide="ignore"):
        med_db = 10.0 * np.log10(np.median(sinr(scenario, uav, sbs, tx, ty, args.geometry, los=True), axis=0))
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
            "sbs": sbs.tolist(),
            "scenario": scenario.to_dict(),
        }
        _emit_json(out)
        return 0
    if res.method == "mc":
        how, err = f"{res.samples} Monte Carlo draws, seed {res.seed}; +- is the standard error", "+- stderr"
    else:  # a deterministic estimator: `samples` counts SINR evaluations, `stderr` is its error estimate
        how, err = f"{res.samples} SINR evaluations; +- is the estimator's error estimate", "+- error"
    print(f"UAV at {_fmt_point(uav)} m, {len(sbs)} SBS(s); geometry {res.geometry}, method {res.method}: {how}")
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
    return 0


# -- thz map --------------------------------------------------------------------------------


def cmd_map(args) -> int:
    scenario = scenario_from_args(args)
    sbs = sbs_from_args(args, scenario)
    do_map = args.z is not None or args.best_z
    if not do_map and args.altitude_profile is None:
        raise CliError("give --z Z or --best-z for the map (or --altitude-profile X,Y for a profile only)")
    out_dir = Path(args.out_dir)
    t0 = time.perf_counter()
    summary: dict = {
        "command": "map",
        "samples": args.samples,
        "seed": args.seed,
        "geometry": args.geometry,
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
            geometry=args.geometry,
            chunk=args.chunk,
            progress=_progress(args),
            method=args.method,
        )
        opt_point = None
        if args.mark_optimum:
            opt = optimum(
                scenario, sbs, seed=args.seed, geometry=args.geometry, progress=_progress(args), method=args.method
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
            f"best cell: {_fmt_point(cell['point'])} m, max outage {cell['max']:.4e} +- {cell['max_stderr']:.1e}; "
            f"worst cell {float(m.max.max()):.4e}",
        ]
        if opt_point is not None:
            lines.append(
                f"optimum (thz optimum): {_fmt_point(opt_point)} m, max outage "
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
            geometry=args.geometry,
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
        _emit_json(summary)
    else:
        print("\n".join(lines + [f"wall time {summary['wall_time_s']:.2f} s"]))
    return 0


# -- thz optimum ----------------------------------------------------------------------------


def cmd_optimum(args) -> int:
    scenario = scenario_from_args(args)
    sbs = sbs_from_args(args, scenario)
    r = optimum(
        scenario,
        sbs,
        start=args.start,
        seed=args.seed,
        geometry=args.geometry,
        grid_xy=args.grid_xy,
        grid_z=args.grid_z,
        search_samples=args.samples,
        final_samples=args.final_samples,
        final_seed=args.final_seed,
        refine_starts=args.refine_starts,
        fixed_z=args.fixed_z,
        progress=_progress(args),
        method=args.method,
    )
    if args.json:
        _emit_json(
            {
                "command": "optimum",
                **r.to_dict(),
                "p_out_th": scenario.p_out_th,
                "sbs": sbs.tolist(),
                "scenario": scenario.to_dict(),
            }
        )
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
        f"optimum hover point: {_fmt_point(r.point)} m (refined from {r.chosen_from}; "
        f"best grid point {_fmt_point(g['best_point'])} m at {g['best_value']:.4e})"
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
        print(f"  {b.name:<16} {_fmt_point(b.point)} m: {b.max:.4e} +- {b.max_stderr:.2e}  ({b.description})")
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
        f"minimum-time flight from {_fmt_point(r.start)} m ({where}): {f.distance_m:.2f} m in "
        f"{f.total_time_s:.2f} s (accelerate {f.phases[0].duration_s:.2f} s, {kind}, brake "
        f"{f.phases[2].duration_s:.2f} s; peak {f.peak_speed:.2f} m/s); "
        f"{'within' if f.total_time_s <= budget else 'OVER'} (T_min + T_max)/2 = {budget:g} s"
    )
    print(
        f"wall time {r.timing_s['total']:.2f} s (grid {r.timing_s['grid']:.2f}, refine {r.timing_s['refine']:.2f}, "
        f"final {r.timing_s['final']:.2f})"
    )
    return 0


# -- entry point ------------------------------------------------------------------------------


def _one_line(exc: BaseException) -> str:
    text = str(exc) or type(exc).__name__
    return " ".join(text.split())


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Runs ``thz`` with ``argv`` (default ``sys.argv[1:]``); returns the exit status."""
    try:
        args = build_parser().parse_args(argv)
    except SystemExit as exc:  # --help / --version print and exit through argparse
        return int(exc.code or 0)
    except CliError as exc:
        print(f"{PROG}: error: {_one_line(exc)}", file=sys.stderr)
        return 2
    try:
        return int(args.func(args))
    except BrokenPipeError:  # the reader (e.g. `| head`) went away: not an input error
        sys.stderr.close()
        return 1
    except (CliError, ValueError, TypeError, OSError) as exc:
        # Bad user input (including the core's range checks and TOML syntax errors,
        # which are ValueErrors); anything else is a bug and keeps its traceback.
        print(f"{PROG}: error: {_one_line(exc)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
