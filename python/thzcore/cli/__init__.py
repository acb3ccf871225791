"""The ``thz`` command line: ``thz outage``, ``thz map``, ``thz optimum``, ``thz train``, ``thz fly``,
``thz sweep``.

Every Scenario field is an option (``--gamma-th-db 3``; per-antenna fields take
``20`` or ``20,20,24``; ``--nlos-loss-db blocked|<dB>``), applied on top of
``--scenario file.toml`` when given. Any bad input ends with exit status 2 and
one line ``thz: error: ...`` on stderr, never a traceback.

Layout: :mod:`.common` holds what every command shares; each command group is a
module with ``SUMMARY`` and ``register(sub, common)`` listed in ``COMMAND_GROUPS``.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from .._extras import MissingExtra
from . import calculator, sweep, training
from .common import PROG, CliError, Parser, common_parent, one_line

COMMAND_GROUPS = (calculator, training, sweep)
"""The modules whose ``register(sub, common)`` adds subcommands, in ``--help`` order."""


def build_parser() -> argparse.ArgumentParser:
    parser = Parser(
        prog=PROG,
        description="THz UAV fronthaul: " + "; ".join(group.SUMMARY for group in COMMAND_GROUPS) + ".",
    )
    sub = parser.add_subparsers(dest="command", parser_class=Parser, required=True)
    common = common_parent()
    for group in COMMAND_GROUPS:
        group.register(sub, common)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Runs ``thz`` with ``argv`` (default ``sys.argv[1:]``); returns the exit status."""
    try:
        args = build_parser().parse_args(argv)
    except SystemExit as exc:  # --help / --version print and exit through argparse
        return int(exc.code or 0)
    except CliError as exc:
        print(f"{PROG}: error: {one_line(exc)}", file=sys.stderr)
        return 2
    try:
        return int(args.func(args))
    except BrokenPipeError:  # the reader (e.g. `| head`) went away: not an input error
        sys.stderr.close()
        return 1
    except (CliError, MissingExtra, ValueError, TypeError, OSError) as exc:
        # Bad user input (including the core's range checks and TOML syntax errors,
        # which are ValueErrors) or a missing optional dependency; anything else is a
        # bug and keeps its traceback.
        print(f"{PROG}: error: {one_line(exc)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted", file=sys.stderr)
        return 130


__all__ = ["COMMAND_GROUPS", "CliError", "build_parser", "main"]
