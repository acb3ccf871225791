"""The training commands: ``thz train`` and ``thz fly``.

The parser needs only :class:`thzcore.train.TD3Config` and :class:`FullConfig`; torch,
stable-baselines3 and gymnasium (the ``train`` extra) are imported when a command runs,
and ``thz fly --policy`` needs none of them.

The TD3 options (``--learning-rate``, ``--batch-size``, ...) are shared by both variants:
with ``--variant full`` they set the :class:`FullConfig` field of the same name. The
fields only the full variant has get options of their own (``--action``, ``--n-envs``,
...); a paper-only option (``--episodes``) with ``--variant full`` is an error, and so is
a full-only option without it. ``--config FILE.toml`` reads ``[td3]`` or ``[full]``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

from .._extras import require
from ..outage import METHODS
from ..scenario import Scenario
from ..train.config import FullConfig, TD3Config
from .common import (
    INT,
    POINT,
    CliError,
    add_field_options,
    add_progress_option,
    field_changes,
    given,
    progress_enabled,
    sbs_from_args,
    sbs_given,
    scenario_from_args,
    topology_seed,
)

SUMMARY = "TD3 training (Algorithm 1), the dynamic network"

_FLY_FILES = ("flight.csv", "summary.json", "outage_time.png", "state.json", "episodes.csv", "algorithm1")
"""What ``thz fly --out`` would overwrite: its own outputs, or a training run's."""

_SHARED_OPTIONS = {"samples": "outage_samples", "method": "outage_method", "geometry": "geometry"}
"""Options of every command that set a TD3Config field: option dest -> field."""


def register(sub: Any, common: argparse.ArgumentParser) -> None:
    """Adds ``train`` and ``fly`` to the ``thz`` subparsers."""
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
    p.add_argument(
        "--trust-run-dir",
        action="store_true",
        help="with --resume: also load a run directory in the old pickle format (checkpoint.zip, "
        "replay_buffer.pkl), which runs code stored in those files; only for run directories you made",
    )
    add_run_options(p, oracle_help="compare with `thz optimum` (default on)")
    add_full_options(p)
    p.set_defaults(func=cmd_train)

    p = sub.add_parser(
        "fly",
        parents=[common],
        help="the dynamic network: Algorithm 1 at every topology change",
        description="Fly through several topology changes: at each, Algorithm 1 from the current position "
        "with the networks carried over (or a trained full policy acting directly), fly, hover.",
    )
    p.add_argument("--changes", type=INT, default=3, help="topologies to fly through (default 3)")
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
    p.add_argument(
        "--overwrite",
        action="store_true",
        help="write into an --out that already holds a flight or a run (its flight files are replaced)",
    )
    add_run_options(p, oracle_help="oracle optimum of every topology for the figure (default on)")
    p.set_defaults(func=cmd_fly)


def add_run_options(p: argparse.ArgumentParser, oracle_help: str) -> None:
    """The options ``train`` and ``fly`` share, then every TD3Config field."""
    default = TD3Config()
    p.add_argument("--start", type=POINT, metavar="X,Y,Z", help="start point, m (default: area centre, mid altitude)")
    p.add_argument(
        "--samples",
        type=INT,
        default=None,
        help=f"Monte Carlo draws per reward with --method mc (default {default.outage_samples})",
    )
    p.add_argument(
        "--method",
        choices=METHODS,
        default=None,
        help=f"outage estimator of the reward (default {default.outage_method})",
    )
    p.add_argument("--oracle", action=argparse.BooleanOptionalAction, default=True, help=oracle_help)
    add_progress_option(p)
    g = p.add_argument_group("TD3 and budget (any TD3Config field; options override --config)")
    g.add_argument("--config", metavar="FILE.toml", help="read TD3Config fields from a TOML file")
    add_field_options(g, dataclasses.fields(TD3Config), "td3_", skip=_SHARED_OPTIONS.values())


def _full_only() -> list[dataclasses.Field[Any]]:
    """FullConfig fields without a TD3Config field or a shared option of the same name."""
    td3 = set(TD3Config.field_names()) | set(_SHARED_OPTIONS.values())
    return [f for f in dataclasses.fields(FullConfig) if f.name not in td3]


def _shown(value: Any) -> str:
    return ",".join(map(str, value)) if isinstance(value, tuple) else str(value)


def add_full_options(p: argparse.ArgumentParser) -> None:
    """The full-only options and ``--init`` of ``thz train``."""
    full, paper = FullConfig(), TD3Config()
    differ = [
        f"{f.name.replace('_', '-')} {_shown(getattr(full, f.name))}"
        for f in dataclasses.fields(FullConfig)
        if f.name in TD3Config.field_names() and getattr(full, f.name) != getattr(paper, f.name)
    ]
    g = p.add_argument_group(
        "full variant (--variant full)",
        "The TD3 options above set the FullConfig field of the same name; its own defaults are "
        + ", ".join(differ).replace("%", "%%")
        + ".",
    )
    fields = _full_only()
    add_field_options(g, [f for f in fields if not isinstance(f.default, bool)], "full_")
    for f in fields:
        if isinstance(f.default, bool):
            g.add_argument(
                "--" + f.name.replace("_", "-"),
                dest="full_" + f.name,
                action=argparse.BooleanOptionalAction,
                default=argparse.SUPPRESS,
                help=f"{f.metadata['doc']} (default {f.default})",
            )
    p.add_argument(
        "--init",
        metavar="PILOT",
        default=None,
        help="warm start: Algorithm 1 with the full observation on the fixed topology, its networks "
        "initialised from a pilot ('default', a full run directory or a pilot .npz); default: the paper setting",
    )
    p.add_argument(
        "--init-anchor",
        choices=("refined", "pilot"),
        default=None,
        help="with --init: the centre of the warm start's trust region, 'refined' (the pilot's refined hover "
        "point on the topology, the default) or 'pilot' (the pilot's own action in each state)",
    )
    p.add_argument(
        "--init-rise",
        type=float,
        default=None,
        metavar="FRACTION",
        help="with --init and the refined anchor: the hover point stays within the distance of the anchor at "
        "which the deterministic outage first rises by this fraction (default 0.02; inf: no such bound)",
    )


def full_config_changes(args: argparse.Namespace) -> dict[str, Any]:
    """The FullConfig fields given on the command line."""
    changes = field_changes(args, "full_")
    td3 = field_changes(args, "td3_")
    paper_only = sorted(k for k in td3 if k not in FullConfig.field_names())
    if paper_only:
        opts = ", ".join("--" + n.replace("_", "-") for n in paper_only)
        raise ValueError(f"{opts} applies to --variant paper only (Algorithm 1), not to --variant full")
    changes.update(td3)
    for option, name in _SHARED_OPTIONS.items():
        value = getattr(args, option, None)
        if value is not None:
            changes[name] = value
    return changes


def full_config_from_args(args: argparse.Namespace) -> FullConfig:
    """``--config`` (its ``[full]`` table, or the defaults) with the options given applied."""
    base = FullConfig.from_toml(args.config) if getattr(args, "config", None) else FullConfig()
    return base.replace(**full_config_changes(args))


def refuse_full_only(args: argparse.Namespace) -> None:
    """A full-only option without ``--variant full`` is a usage error."""
    given = sorted(field_changes(args, "full_"))
    if "total_timesteps" in field_changes(args, "td3_"):  # the full variant's budget; paper trains --episodes
        given.append("total_timesteps")
    if given:
        opts = ", ".join("--" + n.replace("_", "-") for n in given)
        raise ValueError(f"{opts} applies to --variant full only")


def config_changes(args: argparse.Namespace) -> dict[str, Any]:
    """The TD3Config fields given on the command line (options left out are absent)."""
    changes = field_changes(args, "td3_")
    for option, name in _SHARED_OPTIONS.items():
        value = getattr(args, option, None)
        if value is not None:
            changes[name] = value
    return changes


def config_from_args(args: argparse.Namespace) -> TD3Config:
    """``--config`` (or the defaults) with every option given on the command line applied."""
    base = TD3Config.from_toml(args.config) if getattr(args, "config", None) else TD3Config()
    return base.replace(**config_changes(args))


def _topology(args: argparse.Namespace, scenario: Scenario) -> np.ndarray:
    """The SBSs given on the command line, else the initial topology of the network dynamics from --seed."""
    from ..topology import TopologyProcess

    if not sbs_given(args):
        return TopologyProcess(scenario, np.random.default_rng(topology_seed(args))).active_positions
    return sbs_from_args(args, scenario)


def _start(args: argparse.Namespace) -> np.ndarray | None:
    return None if args.start is None else np.array(args.start)


_RUN_DEFINING = {
    "scenario": "--scenario",
    "sbs": "--sbs",
    "sbs_file": "--sbs-file",
    "random": "--random",
    "topology_seed": "--topology-seed",
    "start": "--start",
}
"""Options that define a new run (besides the Scenario fields and --seed): a resumed run keeps its own."""


def _refuse_run_options_on_resume(args: argparse.Namespace, out: Path) -> None:
    """--resume continues a saved run: options that would define another scenario, topology,
    start or seed are refused rather than silently ignored."""
    named = [flag for dest, flag in _RUN_DEFINING.items() if getattr(args, dest, None) is not None]
    named += ["--" + k[len("scn_") :].replace("_", "-") for k in vars(args) if k.startswith("scn_")]
    if given(args, "seed"):
        named.append("--seed")
    if named:
        raise CliError(
            f"--resume continues the run in {out} with its saved scenario, topology, start and seed; "
            f"drop {', '.join(named)} (or start a new run with another --out)"
        )


def _effective_method(args: argparse.Namespace, cfg: TD3Config | FullConfig, out: Path) -> str:
    """The reward's outage estimator of this run: --method, else the resumed run's, else the config's."""
    if args.method is not None:
        return str(args.method)
    if getattr(args, "resume", False):
        from ..train import checkpoint

        state = checkpoint.load_state(out)
        if state is not None:
            saved = (
                checkpoint.full_config_of(out, state)
                if state["variant"] == "full"
                else checkpoint.config_of(out, state)
            )
            return str(saved.outage_method)
    return str(cfg.outage_method)


def _require_train_extra() -> None:
    for module in ("gymnasium", "stable_baselines3", "torch", "matplotlib"):
        require(module, "train")


def cmd_train(args: argparse.Namespace) -> int:
    _require_train_extra()
    from ..train import checkpoint
    from ..train.interrupt import TrainingInterrupted

    out = Path(args.out or f"runs/{args.variant}-seed{args.seed}")
    if args.init_anchor is not None and args.init is None:
        raise ValueError("--init-anchor applies to a warm start (--init PILOT) only")
    if args.init_rise is not None and args.init is None:
        raise ValueError("--init-rise applies to a warm start (--init PILOT) only")
    if args.variant == "full":
        if args.init is not None:
            raise ValueError("--init applies to --variant paper (Algorithm 1 from a pilot), not to --variant full")
        full_cfg = full_config_from_args(args)
    else:
        refuse_full_only(args)
    cfg = config_from_args(args) if args.variant == "paper" else TD3Config()
    if args.resume and args.overwrite:
        raise ValueError("--resume and --overwrite exclude each other")
    if args.resume:
        _refuse_run_options_on_resume(args, out)
    run_cfg = full_cfg if args.variant == "full" else cfg
    if args.samples is not None and _effective_method(args, run_cfg, out) == "quadrature":
        raise CliError("--samples sets Monte Carlo draws of the reward; its quadrature draws none (add --method mc)")
    if args.variant == "full" and not args.resume:
        ignored = [
            flag for dest, flag in _RUN_DEFINING.items() if dest != "scenario" and getattr(args, dest) is not None
        ]
        if ignored:
            raise CliError(
                f"--variant full trains on topologies and starts drawn every episode; {', '.join(ignored)} do not apply"
            )
    if not args.resume and checkpoint.holds_run(out):
        if not args.overwrite:
            raise ValueError(
                f"{out} already holds a training run: continue it with --resume, "
                "replace it with --overwrite, or choose another --out"
            )
        checkpoint.clear(out)
    try:
        if args.variant == "full":
            from ..train.full import train_full

            summary = train_full(
                scenario_from_args(args),
                full_cfg,
                seed=args.seed,
                run_dir=out,
                resume=args.resume,
                progress=progress_enabled(args),
                cfg_changes=full_config_changes(args) if args.resume else None,
                trust_run_dir=args.trust_run_dir,
            )
        elif args.init is not None:
            from ..train.warm import DEFAULT_ANCHOR, run_warm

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
                start=_start(args),
                oracle=args.oracle,
                progress=progress_enabled(args),
                anchor=args.init_anchor or DEFAULT_ANCHOR,
                rise=args.init_rise,
            )
            summary = _paper_summary(result)
        else:
            from ..train.paper_run import run_paper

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
                start=_start(args),
                oracle=args.oracle,
                progress=progress_enabled(args),
                cfg_changes=config_changes(args) if args.resume else None,
                trust_run_dir=args.trust_run_dir,
            )
            summary = _paper_summary(result)
    except TrainingInterrupted as exc:
        variant = " --variant full" if args.variant == "full" else ""
        print(f"thz: {exc}; continue with: thz train{variant} --resume --out {out}", file=sys.stderr)
        return 130
    if args.json:
        print(json.dumps(summary, indent=2, allow_nan=False))
    else:
        for k, v in summary.items():
            print(f"{k:>26}: {v}")
    return 0


def _paper_summary(r: dict[str, Any]) -> dict[str, Any]:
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


def cmd_fly(args: argparse.Namespace) -> int:
    if args.policy is None:  # Algorithm 1 trains; a pilot flies with numpy only
        _require_train_extra()
    from ..train.dynamic import fly_dynamic
    from ..train.interrupt import TrainingInterrupted

    if "total_timesteps" in field_changes(args, "td3_"):
        raise CliError("--total-timesteps is the budget of thz train --variant full; thz fly trains --episodes")
    cfg = config_from_args(args)
    scenario = scenario_from_args(args)
    out = Path(args.out or f"runs/fly-seed{args.seed}")
    if args.samples is not None and _effective_method(args, cfg, out) == "quadrature":
        raise CliError("--samples sets Monte Carlo draws of the reward; its quadrature draws none (add --method mc)")
    if sbs_given(args) or args.topology_seed is not None:
        raise CliError(
            "thz fly draws its topologies from --seed (the network dynamics); --sbs, --sbs-file, --random and "
            "--topology-seed do not apply"
        )
    existing = [f for f in _FLY_FILES if (out / f).exists()]
    if existing and not args.overwrite:
        raise CliError(
            f"{out} already holds {', '.join(existing)}: replace them with --overwrite, or choose another --out"
        )
    try:
        summary = fly_dynamic(
            scenario,
            cfg,
            seed=args.seed,
            changes=args.changes,
            run_dir=out,
            start=_start(args),
            policy=args.policy,
            oracle=args.oracle,
            progress=progress_enabled(args),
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
        print(f"time-averaged network outage over the flight: {summary['mean_outage']:.4g}")
        print(f"time series: {out / 'flight.csv'}; figure: {out / 'outage_time.png'}")
    return 0
