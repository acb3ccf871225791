"""``thz sweep SPEC.toml``: the command-line face of :func:`thzcore.sweep.run`.

The parser needs nothing beyond the standard library; pyarrow and Ray (the ``sweep``
extra) are imported when the command runs.
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

from .common import INT, CliError, add_progress_option, progress_enabled

SUMMARY = "parameter sweeps on Ray"


def register(sub: Any, common: argparse.ArgumentParser) -> None:
    """Adds ``sweep`` to the ``thz`` subparsers (it takes no scenario options: the spec holds them)."""
    p = sub.add_parser(
        "sweep",
        help="run every point of a sweep spec as a Ray task into a Parquet table",
        description="Run a sweep spec (TOML): one task per grid point, rows in a Parquet table keyed by a hash "
        "of their inputs; a rerun computes only the missing rows.",
    )
    p.add_argument("spec", nargs="?", metavar="SPEC.toml", help="the sweep spec")
    p.add_argument("--out", metavar="FILE.parquet", help="results table (default: the spec's out, else SPEC.parquet)")
    p.add_argument("--csv", action="store_true", help="also write the table as CSV beside it")
    p.add_argument(
        "--backend", choices=("ray", "serial"), default="ray", help="Ray tasks or this process (default ray)"
    )
    p.add_argument(
        "--address",
        metavar="HOST:PORT|auto",
        help="join a running Ray cluster (default: an embedded local Ray on this machine's cores)",
    )
    p.add_argument("--num-cpus", type=INT, metavar="N", help="CPUs of the embedded Ray (default: all cores)")
    p.add_argument(
        "--threads-per-task",
        type=INT,
        metavar="N",
        help="Ray CPUs and RAYON_NUM_THREADS of each task, so tasks x threads <= cores (default 1; ray backend)",
    )
    p.add_argument(
        "--node-ip-address",
        metavar="ADDR",
        help="address of the embedded Ray node (default: env THZCORE_RAY_NODE_IP, else Ray's choice)",
    )
    add_progress_option(p)
    p.add_argument("--dry-run", action="store_true", help="check the spec, print the grid and what is left")
    p.add_argument("--list-tasks", action="store_true", help="print every task with its parameters")
    p.set_defaults(func=cmd_sweep)


def cmd_sweep(args: argparse.Namespace) -> int:
    from ..sweep import SweepInterrupted, describe_tasks, load_spec, plan, run
    from ..sweep.spec import check_out
    from ..sweep.store import ResultStore

    if args.list_tasks:
        print(describe_tasks())
        return 0
    if args.spec is None:
        raise ValueError("give a spec: thz sweep SPEC.toml (thz sweep --list-tasks shows the tasks)")
    if args.backend == "serial":
        ray_only = ("address", "num_cpus", "threads_per_task", "node_ip_address")
        given = ["--" + d.replace("_", "-") for d in ray_only if getattr(args, d) is not None]
        if given:
            raise CliError(
                f"{', '.join(given)} applies to --backend ray only: the serial backend runs every task in this "
                "process on the core's own threads (set RAYON_NUM_THREADS to limit them)"
            )
    spec = load_spec(args.spec)
    if args.dry_run:
        points = plan(spec)
        out = check_out(args.out, "--out") if args.out is not None else spec.out
        if out is None:
            raise ValueError("give --out FILE.parquet")
        left = sum(not ResultStore(out).done(p.job.key) for p in points)
        print(f"{spec.source}: task {spec.task}, {len(points)} points, {left} to compute; table {out}")
        return 0
    try:
        result = run(
            spec,
            out=None if args.out is None else check_out(args.out, "--out"),
            backend=args.backend,
            address=args.address,
            num_cpus=args.num_cpus,
            threads_per_task=args.threads_per_task,
            node_ip_address=args.node_ip_address,
            csv=args.csv,
            progress=progress_enabled(args),
        )
    except SweepInterrupted as exc:
        print(f"thz: interrupted: {exc.result.summary()}", file=sys.stderr)
        return 130
    print(result.summary())
    if result.failed:
        errors = [e for e in result.table.column("error").to_pylist() if e is not None]
        print(f"thz: {result.failed} task(s) failed; first error: {errors[0]}", file=sys.stderr)
        return 1
    return 0
