"""``thz sweep SPEC.toml``: the command-line face of :func:`thzcore.sweep.run`."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

SUMMARY = "parameter sweeps on Ray (thz sweep)"


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"{value} is out of range: allowed an integer >= 1")
    return value


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("spec", nargs="?", metavar="SPEC.toml", help="the sweep spec (see thzcore.sweep.spec)")
    p.add_argument(
        "--out", metavar="FILE.parquet", help="the results table (default: the spec's out, else SPEC.parquet)"
    )
    p.add_argument("--csv", action="store_true", help="also write the table as CSV beside it")
    p.add_argument(
        "--backend", choices=("ray", "serial"), default="ray", help="Ray tasks or this process (default ray)"
    )
    p.add_argument(
        "--address",
        metavar="HOST:PORT|auto",
        help="join a running Ray cluster (default: an embedded local Ray on this machine's cores)",
    )
    p.add_argument("--num-cpus", type=_positive_int, metavar="N", help="CPUs of the embedded Ray (default: all)")
    p.add_argument(
        "--threads-per-task",
        type=_positive_int,
        default=1,
        metavar="N",
        help="Ray CPUs and RAYON_NUM_THREADS of each task, so tasks x threads <= cores (default 1)",
    )
    p.add_argument(
        "--node-ip-address",
        metavar="ADDR",
        help="address of the embedded Ray node (default: env THZCORE_RAY_NODE_IP, else Ray's choice)",
    )
    p.add_argument(
        "--progress",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="progress bar on stderr (default: when stderr is a terminal)",
    )
    p.add_argument(
        "--dry-run", action="store_true", help="check the spec, print the grid and what is left; run nothing"
    )
    p.add_argument("--list-tasks", action="store_true", help="print every task with its parameters and exit")


def run(args: Any) -> int:
    from . import SweepInterrupted, describe_tasks, load_spec, plan
    from . import run as run_sweep
    from .store import ResultStore

    if args.list_tasks:
        print(describe_tasks())
        return 0
    if args.spec is None:
        raise ValueError("give a spec: thz sweep SPEC.toml (thz sweep --list-tasks shows the tasks)")
    spec = load_spec(args.spec)
    if args.dry_run:
        points = plan(spec)
        out = Path(args.out) if args.out else spec.out
        if out is None:
            raise ValueError("give --out FILE.parquet")
        store = ResultStore(out)
        left = sum(not store.done(p.job.key) for p in points)
        print(f"{spec.source}: task {spec.task}, {len(points)} points, {left} to compute; table {out}")
        return 0
    progress = sys.stderr.isatty() if args.progress is None else bool(args.progress)
    try:
        result = run_sweep(
            spec,
            out=args.out,
            backend=args.backend,
            address=args.address,
            num_cpus=args.num_cpus,
            threads_per_task=args.threads_per_task,
            node_ip_address=args.node_ip_address,
            csv=args.csv,
            progress=progress,
        )
    except SweepInterrupted as exc:
        print(f"thz: interrupted: {exc.result.summary()}", file=sys.stderr)
        return 130
    print(result.summary())
    if result.failed:
        errors = [e for e in result.table.column("error").to_pylist() if e is not None]
        print(f"{result.failed} task(s) failed; first error: {errors[0] if errors else '?'}", file=sys.stderr)
        return 1
    return 0
