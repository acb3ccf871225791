"""What every ``thz`` command shares: the parser class, the option types, options
generated from dataclass fields, the scenario/topology/estimation options and
turning them into a ``Scenario`` and SBS positions.

A command group module (``calculator``, ``training``, ...) defines ``SUMMARY`` (a
phrase for ``thz --help``) and ``register(sub, common)``, which adds its
subcommands to ``sub`` with ``parents=[common]`` and ``set_defaults(func=...)``;
``func(args)`` returns the exit status.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from collections.abc import Callable, Iterable
from typing import Any, NoReturn, TypeVar

import numpy as np

from .._fields import doc_of
from ..channel import DEFAULT_GEOMETRY, GEOMETRIES, Geometry
from ..scenario import Scenario
from ..topology_io import parse_float, parse_int, parse_point, resolve_sbs

PROG = "thz"

T = TypeVar("T")


class CliError(Exception):
    """A usage error; reported as one line and exit status 2."""


class Parser(argparse.ArgumentParser):
    """argparse that raises instead of printing usage and exiting, so ``main`` owns the message."""

    def error(self, message: str) -> NoReturn:
        raise CliError(message)


# -- option types: text -> value, ValueError reported by argparse as "argument --x: ..." -----


def argtype(fn: Callable[[str], T], name: str) -> Callable[[str], T]:
    """Wraps a parser so argparse reports its message (ArgumentTypeError) instead of its own."""

    def parse(text: str) -> T:
        try:
            return fn(text)
        except ValueError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None

    parse.__name__ = name
    return parse


INT = argtype(parse_int, "int")
"""Every integer option: ``20``, ``20.0`` and ``1e5`` are integers, ``2.5`` is refused."""
FLOAT = argtype(parse_float, "float")
POINT = argtype(lambda t: parse_point(t, 3), "point")
"""A UAV position ``X,Y,Z`` in m."""
GROUND = argtype(lambda t: parse_point(t, 2), "xy")
"""A ground position ``X,Y`` in m."""


def _int_list(text: str) -> tuple[int, ...]:
    return tuple(parse_int(p) for p in text.split(","))


def _one_or_many(cast: Callable[[str], Any]) -> Callable[[str], Any]:
    def parse(text: str) -> Any:
        values = tuple(cast(p) for p in text.split(","))
        return values[0] if len(values) == 1 else values

    return parse


def _or_none(word: str) -> Callable[[str], float | None]:
    def parse(text: str) -> float | None:
        if text.strip().lower() == word:
            return None
        try:
            return parse_float(text)
        except ValueError:
            raise ValueError(f"{text!r} is neither a number nor {word!r}") from None

    return parse


# -- options generated from dataclass fields (Scenario, TD3Config) --------------------------


def _field_option(field: dataclasses.Field[Any]) -> dict[str, Any]:
    """``add_argument`` keywords of the option for one field, from its default and metadata."""
    meta, default = field.metadata, field.default
    none_text = meta.get("none_text")
    if none_text is not None:
        return {"type": argtype(_or_none(none_text), f"number|{none_text}"), "metavar": f"X|{none_text}"}
    if meta.get("per_antenna"):
        if isinstance(default, int):
            return {"type": argtype(_one_or_many(parse_int), "ints"), "metavar": "N[,N...]"}
        return {"type": argtype(_one_or_many(parse_float), "floats"), "metavar": "X[,X...]"}
    if isinstance(default, tuple):
        return {"type": argtype(_int_list, "ints"), "metavar": "N[,N...]"}
    if isinstance(default, str):
        choices = meta.get("choices")
        return {"choices": choices} if choices else {"metavar": "NAME"}
    if isinstance(default, int) and not isinstance(default, bool):
        return {"type": INT, "metavar": "N"}
    return {"type": FLOAT, "metavar": "X"}


def _show_default(field: dataclasses.Field[Any]) -> str:
    default = field.default
    if default is None:
        return str(field.metadata.get("none_text", "none"))
    if isinstance(default, tuple):
        return ",".join(map(str, default))
    return str(default)


def add_field_options(
    group: argparse._ArgumentGroup, fields: Iterable[dataclasses.Field[Any]], prefix: str, skip: Iterable[str] = ()
) -> None:
    """One ``--field-name`` option per field (stored as ``<prefix><name>``, absent unless given)."""
    skipped = set(skip)
    for f in fields:
        if f.name in skipped:
            continue
        group.add_argument(
            "--" + f.name.replace("_", "-"),
            dest=prefix + f.name,
            default=argparse.SUPPRESS,
            help=f"{doc_of(f)} (default {_show_default(f)})".replace("%", "%%"),
            **_field_option(f),
        )


def field_changes(args: argparse.Namespace, prefix: str) -> dict[str, Any]:
    """The fields given on the command line by :func:`add_field_options` options."""
    return {k[len(prefix) :]: v for k, v in vars(args).items() if k.startswith(prefix)}


# -- the options every command takes -----------------------------------------------------------


def common_parent() -> argparse.ArgumentParser:
    """Scenario fields, topology and estimation options (a parent of every subcommand)."""
    p = Parser(add_help=False)
    sc = p.add_argument_group("scenario (any field of thzcore.Scenario; options override --scenario)")
    sc.add_argument("--scenario", metavar="FILE.toml", help="read Scenario fields from a TOML file")
    add_field_options(sc, Scenario.fields(), "scn_")
    topo = p.add_argument_group("topology (exactly one of --sbs, --sbs-file, --random)")
    topo.add_argument("--sbs", action="append", metavar="X,Y", help="an SBS ground position in m (repeat per SBS)")
    topo.add_argument("--sbs-file", metavar="FILE.csv", help="CSV file with header x,y and one SBS per row")
    topo.add_argument("--random", type=INT, metavar="M", help="M SBSs uniform in the area (thzcore.random_topology)")
    topo.add_argument("--topology-seed", type=INT, metavar="S", help="seed of --random (default: the value of --seed)")
    est = p.add_argument_group("estimation")
    est.add_argument(
        "--seed",
        type=INT,
        default=0,
        metavar="S",
        help="Monte Carlo seed (default 0); also the --random topology seed unless --topology-seed",
    )
    est.add_argument(
        "--geometry",
        choices=GEOMETRIES,
        default=None,
        help=f"geometry model (default {DEFAULT_GEOMETRY}; train/fly: the --config file's)",
    )
    est.add_argument("--json", action="store_true", help="print one JSON object instead of a table")
    return p


def add_progress_option(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--progress",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="progress bar on stderr (default: when stderr is a terminal)",
    )


def progress_enabled(args: argparse.Namespace) -> bool:
    return sys.stderr.isatty() if args.progress is None else bool(args.progress)


def geometry_from_args(args: argparse.Namespace) -> Geometry:
    """``--geometry`` (argparse checked its choices), or the API's default when it was not given."""
    geometry: Geometry = args.geometry if args.geometry is not None else DEFAULT_GEOMETRY
    return geometry


def scenario_from_args(args: argparse.Namespace) -> Scenario:
    """The TOML file's scenario (or the defaults) with every given field option applied."""
    base = Scenario()
    if args.scenario:
        try:
            base = Scenario.from_toml(args.scenario)
        except ValueError as exc:  # TOML syntax, unknown or out-of-range field: say which file
            raise ValueError(f"{args.scenario}: {exc}") from None
    changes = field_changes(args, "scn_")
    return base.replace(**changes) if changes else base


def topology_seed(args: argparse.Namespace) -> int:
    return int(args.topology_seed if args.topology_seed is not None else args.seed)


def sbs_given(args: argparse.Namespace) -> bool:
    return args.sbs is not None or args.sbs_file is not None or args.random is not None


def sbs_from_args(args: argparse.Namespace, scenario: Scenario) -> np.ndarray:
    return resolve_sbs(scenario, args.sbs, args.sbs_file, args.random, topology_seed(args))


# -- output ------------------------------------------------------------------------------------


def emit_json(obj: dict[str, Any]) -> None:
    print(json.dumps(obj, indent=2, allow_nan=False))


def fmt_point(p: Iterable[float]) -> str:
    return "(" + ", ".join(f"{float(v):.2f}" for v in p) + ")"


def one_line(exc: BaseException) -> str:
    text = str(exc) or type(exc).__name__
    return " ".join(text.split())
