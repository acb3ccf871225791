"""``thz train`` and ``thz fly``: the command-line face of the trainer.

Registered into the ``thz`` parser by :func:`add_parsers`; torch and
stable-baselines3 are imported only when a command runs.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from . import full_options
from .config import TD3Config

# TD3Config fields that the shared options already cover (--geometry, --samples, --method).
_SHARED = {"geometry", "outage_samples", "outage_method"}


def _td3_options(p: argparse.ArgumentParser, argtype) -> None:
    g = p.add_argument_group("TD3 and budget (any TD3Config field; options override --config)")
    g.add_argument("--config", metavar="FILE.toml", help="read TD3Config fields from a TOML file")
    doc = _field_docs()
    for f in TD3Config.field_names():
        if f in _SHARED:
            continue
        default = getattr(TD3Config(), f)
        if f == "net_arch":
            typ, metavar = argtype(lambda t: tuple(int(x) for x in t.split(",")), "widths"), "W[,W...]"
        elif isinstance(default, str):
            typ, metavar = str, "NAME"
        elif isinstance(default, int):
            typ, metavar = argtype(lambda t: int(t), "int"), "N"
        else:
            typ, metavar = argtype(lambda t: float(t), "float"), "X"
        g.add_argument(
            "--" + f.replace("_", "-"),
            dest="td3_" + f,
            type=typ,
            metavar=metavar,
            default=argparse.SUPPRESS,
            help=f"{doc[f]} (default {default if f != 'net_arch' else ','.join(map(str, default))})",
        )


def _field_docs() -> dict:
    """First line of each TD3Config field's docstring, for --help."""
    import ast
    import inspect

    tree = ast.parse(inspect.getsource(TD3Config))
    body = tree.body[0].body
    docs = {}
    for node, nxt in zip(body, body[1:]):
        if isinstance(node, ast.AnnAssign) and isinstance(nxt, ast.Expr) and isinstance(nxt.value, ast.Constant):
            docs[node.target.id] = str(nxt.value.value).strip().splitlines()[0]
    return docs


def config_changes(args) -> dict:
    """The TD3Config fields given on the command line (``--geometry`` has a default
    of its own, so it counts only in :func:`config_from_args`, not on resume)."""
    changes = {k[4:]: v for k, v in vars(args).items() if k.startswith("td3_")}
    if getattr(args, "samples", None) is not None:
        changes["outage_samples"] = args.samples
    if getattr(args, "method", None) is not None:
        changes["outage_method"] = args.method
    return changes


def config_from_args(args) -> TD3Config:
    base = TD3Config.from_toml(args.config) if getattr(args, "config", None) else TD3Config()
    # --geometry always has a value; its default must not override a --config file's choice.
    geometry = base.geometry if args.geometry == "exact3d" else args.geometry
    return base.replace(**config_changes(args), geometry=geometry)


def add_parsers(sub, common, argtype, point) -> None:
    """Adds ``train`` and ``fly`` to the ``thz`` subparsers."""
    from ..outage import METHODS

    cnt = argtype(lambda t: int(t), "int")
    p = sub.add_parser(
        "train",
        parents=[common],
        help="Algorithm 1 (TD3) on one topology, or the generalising full policy",
        description="Train TD3: Algorithm 1 on the paper variant for one topology (default), or --variant full.",
    )
    p.add_argument("--variant", choices=("paper", "full"), default="paper", help="which env (default paper)")
    p.add_argument("--out", metavar="DIR", help="run directory (default runs/<variant>-seed<S>)")
    p.add_argument("--resume", action="store_true", help="continue the run in --out from its last checkpoint")
    p.add_argument(
        "--overwrite",
        action="store_true",
        help="start afresh in an --out that already holds a run (its files are replaced)",
    )
    _run_options(p, argtype, point, METHODS, oracle_help="compare with `thz optimum` (default on)")
    full_options.add_arguments(p, argtype)
    p.set_defaults(func=cmd_train)

    p = sub.add_parser(
        "fly",
        parents=[common],
        help="the dynamic network: Algorithm 1 at every topology change",
        description="Fly through several topology changes: at each, Algorithm 1 from the current position "
        "with the networks carried over (or a trained full policy acting directly), fly, hover.",
    )
    p.add_argument("--changes", type=cnt, default=3, help="topologies to fly through (default 3)")
    p.add_argument(
        "--policy",
        metavar="PILOT",
        help="a pilot to fly with: 'default' (the one shipped), a `thz train --variant full` run directory "
        "or a pilot .npz file (default: Algorithm 1, trained at every change)",
    )
    p.add_argument(
        "--refine",
        action="store_true",
        help="with --policy: refine the pilot's hover point with the deterministic outage once it hovers",
    )
    p.add_argument("--out", metavar="DIR", help="output directory (default runs/fly-seed<S>)")
    _run_options(p, argtype, point, METHODS, oracle_help="oracle optimum of every topology for the figure (default on)")
    p.set_defaults(func=cmd_fly)


def _run_options(p, argtype, point, methods, oracle_help: str) -> None:
    """The options ``train`` and ``fly`` share, then every TD3Config field."""
    cnt = argtype(lambda t: int(t), "int")
    default = TD3Config()
    p.add_argument("--start", type=point, metavar="X,Y,Z", help="start point, m (default: area centre, mid altitude)")
    p.add_argument(
        "--samples",
        type=cnt,
        default=None,
        help=f"Monte Carlo draws per reward with --method mc (default {default.outage_samples})",
    )
    p.add_argument(
        "--method",
        choices=methods,
        default=None,
        help=f"outage estimator of the reward (default {default.outage_method})",
    )
    p.add_argument("--oracle", action=argparse.BooleanOptionalAction, default=True, help=oracle_help)
    p.add_argument(
        "--progress",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="progress bar on stderr (default: when stderr is a terminal)",
    )
    _td3_options(p, argtype)


def _progress(args) -> bool:
    return sys.stderr.isatty() if args.progress is None else bool(args.progress)


def _topology(args, scenario):
    """The SBSs given on the command line, else SPEC section 6's initial topology from --seed."""
    from ..cli import sbs_from_args
    from ..topology import TopologyProcess

    if args.sbs is None and args.sbs_file is None and args.random is None:
        seed = args.topology_seed if args.topology_seed is not None else args.seed
        return TopologyProcess(scenario, np.random.default_rng(seed)).active_positions
    return sbs_from_args(args, scenario)


def cmd_train(args) -> int:
    from ..cli import scenario_from_args
    from . import checkpoint
    from .algorithm1 import TrainingInterrupted

    cfg = config_from_args(args)
    out = Path(args.out or f"runs/{args.variant}-seed{args.seed}")
    if args.resume and args.overwrite:
        raise ValueError("--resume and --overwrite exclude each other")
    if not args.resume and checkpoint.holds_run(out):
        if not args.overwrite:
            raise ValueError(
                f"{out} already holds a training run: continue it with --resume, "
                "replace it with --overwrite, or choose another --out"
            )
        checkpoint.clear(out)
    try:
        if args.variant == "full":
            from .full import train_full

            if args.init is not None:
                raise ValueError("--init applies to --variant paper (Algorithm 1 from a pilot), not to --variant full")
            scenario = scenario_from_args(args)
            summary = train_full(
                scenario,
                full_options.config_from_args(args),
                seed=args.seed,
                run_dir=out,
                resume=args.resume,
                progress=_progress(args),
                cfg_changes=full_options.config_changes(args) if args.resume else None,
            )
        elif args.init is not None:
            from .warm import run_warm

            full_options.refuse_full_only(args)
            if args.resume:
                raise ValueError("--resume of a warm-started run is not supported: start it again with --init")
            scenario = scenario_from_args(args)
            result = run_warm(
                scenario,
                _topology(args, scenario),
                cfg,
                args.init,
                seed=args.seed,
                run_dir=out,
                start=None if args.start is None else np.array(args.start),
                oracle=args.oracle,
                progress=_progress(args),
            )
            summary = _paper_summary(result)
        else:
            from .paper_run import run_paper

            full_options.refuse_full_only(args)
            if args.resume:
                scenario, sbs = None, None
            else:
                scenario = scenario_from_args(args)
                sbs = _topology(args, scenario)
            result = run_paper(
                scenario,
                sbs,
                cfg,
                seed=args.seed,
                run_dir=out,
                resume=args.resume,
                start=None if args.start is None else np.array(args.start),
                oracle=args.oracle,
                progress=_progress(args),
                cfg_changes=config_changes(args) if args.resume else None,
            )
            summary = _paper_summary(result)
    except TrainingInterrupted as exc:
        print(f"thz: {exc}; continue with: thz train --resume --out {out}", file=sys.stderr)
        return 130
    if args.json:
        print(json.dumps(summary, indent=2, allow_nan=False))
    else:
        for k, v in summary.items():
            print(f"{k:>26}: {v}")
    return 0


def _paper_summary(r: dict) -> dict:
    s = {
        "episodes": r["episodes"],
        "convergence_episode": r["convergence_episode"],
        "start_outage": round(r["start_outage"], 6),
        "hover_point_m": [round(v, 2) for v in r["hover_point"]],
        "hover_outage": round(r["hover"]["max"], 6),
        "trajectory_time_s": round(r["trajectory_time_s"], 2),
        "min_time_bound_s": round(r["min_time_bound_s"], 2),
    }
    if "oracle" in r:
        s["oracle_point_m"] = [round(v, 2) for v in r["oracle"]["point"]]
        s["oracle_outage"] = round(r["oracle"]["max"], 6)
        s["hover_over_oracle"] = round(r["oracle"]["hover_over_oracle"], 4)
        for name, b in r["baselines"].items():
            s[f"{name}_outage"] = round(b["max"], 6)
    return s


def cmd_fly(args) -> int:
    from ..cli import scenario_from_args
    from .algorithm1 import TrainingInterrupted
    from .dynamic import fly_dynamic

    cfg = config_from_args(args)
    scenario = scenario_from_args(args)
    out = Path(args.out or f"runs/fly-seed{args.seed}")
    try:
        summary = fly_dynamic(
            scenario,
            cfg,
            seed=args.seed,
            changes=args.changes,
            run_dir=out,
            start=None if args.start is None else np.array(args.start),
            policy=args.policy,
            oracle=args.oracle,
            progress=_progress(args),
            refine=args.refine,
        )
    except TrainingInterrupted as exc:
        print(f"thz: {exc}", file=sys.stderr)
        return 130
    if args.json:
        print(json.dumps(summary, indent=2, allow_nan=False))
    else:
        for seg in summary["segments"]:
            t_ep = seg["trajectory_time_s"]
            print(
                f"topology {seg['topology']}: {seg['n_sbs']} SBSs, t = {seg['t_start_s']:.1f}..{seg['t_end_s']:.1f} s, "
                + (f"T_ep = {t_ep:.1f} s, " if t_ep is not None else "")
                + f"outage at the end {seg['hover_outage']:.4g}"
                + (f", oracle {seg['oracle_outage']:.4g}" if seg.get("oracle_outage") is not None else "")
            )
        print(f"time series: {out / 'flight.csv'}; figure: {out / 'outage_time.png'}")
    return 0
