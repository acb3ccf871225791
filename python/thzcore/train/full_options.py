"""``thz train`` options of the full variant (:class:`FullConfig`) and of the warm start.

The TD3 options (``--learning-rate``, ``--batch-size``, ...) are shared with the paper
variant: given with ``--variant full`` they set the :class:`FullConfig` field of the same
name. The fields only the full variant has get options of their own (``--action``,
``--n-envs``, ...); a paper-only option (``--episodes``) with ``--variant full`` is an
error, and so is a full-only option without it. ``--config FILE.toml`` reads the
``[full]`` table for the full variant.
"""

from __future__ import annotations

import argparse
import ast
import inspect
from collections.abc import Callable
from typing import Any

from .config import FullConfig, TD3Config

_SHARED_CLI = {"geometry": "geometry", "outage_samples": "samples", "outage_method": "method"}
"""FullConfig fields set by the shared options --geometry, --samples, --method."""


def _docs() -> dict[str, str]:
    tree = ast.parse(inspect.getsource(FullConfig))
    body = tree.body[0].body  # type: ignore[attr-defined]
    docs = {}
    for node, nxt in zip(body, body[1:]):
        if isinstance(node, ast.AnnAssign) and isinstance(nxt, ast.Expr) and isinstance(nxt.value, ast.Constant):
            docs[node.target.id] = str(nxt.value.value).strip().splitlines()[0]  # type: ignore[union-attr]
    return docs


def full_only_fields() -> tuple[str, ...]:
    """FullConfig fields that TD3Config does not have."""
    return tuple(f for f in FullConfig.field_names() if f not in TD3Config.field_names() and f not in _SHARED_CLI)


def add_arguments(p: argparse.ArgumentParser, argtype: Callable) -> None:
    """Adds the full-only options and ``--init`` to the ``thz train`` parser."""
    g = p.add_argument_group("full variant (--variant full; shared TD3 options above set the same FullConfig fields)")
    doc = _docs()
    default = FullConfig()
    for f in full_only_fields():
        value = getattr(default, f)
        if isinstance(value, bool):
            g.add_argument(
                "--" + f.replace("_", "-"),
                dest="full_" + f,
                action=argparse.BooleanOptionalAction,
                default=argparse.SUPPRESS,
                help=f"{doc[f]} (default {value})",
            )
            continue
        if isinstance(value, tuple):
            typ, metavar, shown = (
                argtype(lambda t: tuple(int(x) for x in t.split(",")), "widths"),
                "W[,W...]",
                ",".join(map(str, value)),
            )
        elif isinstance(value, str):
            typ, metavar, shown = str, "NAME", value
        elif isinstance(value, int):
            typ, metavar, shown = argtype(lambda t: int(t), "int"), "N", value
        else:
            typ, metavar, shown = argtype(lambda t: float(t), "float"), "X", value
        g.add_argument(
            "--" + f.replace("_", "-"),
            dest="full_" + f,
            type=typ,
            metavar=metavar,
            default=argparse.SUPPRESS,
            help=f"{doc[f]} (default {shown})",
        )
    p.add_argument(
        "--init",
        metavar="PILOT",
        default=None,
        help="warm start: Algorithm 1 with the full observation on the fixed topology, its networks "
        "initialised from a pilot ('default', a full run directory or a pilot .npz); default: the paper setting",
    )


def config_changes(args: argparse.Namespace) -> dict[str, Any]:
    """The FullConfig fields given on the command line."""
    given = vars(args)
    changes: dict[str, Any] = {}
    paper_only = []
    for key, value in given.items():
        if key.startswith("full_"):
            changes[key[5:]] = value
        elif key.startswith("td3_"):
            name = key[4:]
            if name in FullConfig.field_names():
                changes[name] = value
            else:
                paper_only.append(name)
    if paper_only:
        opts = ", ".join("--" + n.replace("_", "-") for n in sorted(paper_only))
        raise ValueError(f"{opts} applies to --variant paper only (Algorithm 1), not to --variant full")
    if getattr(args, "samples", None) is not None:
        changes["outage_samples"] = args.samples
    if getattr(args, "method", None) is not None:
        changes["outage_method"] = args.method
    return changes


def config_from_args(args: argparse.Namespace) -> FullConfig:
    base = FullConfig.from_toml(args.config) if getattr(args, "config", None) else FullConfig()
    geometry = base.geometry if args.geometry == "exact3d" else args.geometry
    return base.replace(**config_changes(args), geometry=geometry)


def refuse_full_only(args: argparse.Namespace) -> None:
    """A full-only option without ``--variant full`` is a usage error."""
    given = sorted(k[5:] for k in vars(args) if k.startswith("full_"))
    if given:
        opts = ", ".join("--" + n.replace("_", "-") for n in given)
        raise ValueError(f"{opts} applies to --variant full only")
