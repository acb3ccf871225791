"""Parsing command-line geometry: points like ``X,Y,Z``, SBS CSV files and seeded random topologies.

Every function raises ValueError with a message naming the input on bad data,
so the CLI can turn it into a one-line error.
"""

from __future__ import annotations

import csv
import decimal
import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from .outage import random_topology
from .scenario import Scenario


def _prefix(name: str | None) -> str:
    return f"{name}: " if name else ""


def parse_float(text: str, name: str | None = None) -> float:
    """A finite float from ``text``; ValueError (naming ``name`` when given) otherwise."""
    try:
        value = float(text.strip())
    except (ValueError, AttributeError):
        raise ValueError(f"{_prefix(name)}{text!r} is not a number") from None
    if not math.isfinite(value):
        raise ValueError(f"{_prefix(name)}{text!r} is not a finite number")
    return value


MAX_INT_DIGITS = 40
"""Longest integer (decimal digits) the parser builds; every range check happens after it."""


def parse_int(text: str, name: str | None = None) -> int:
    """An integer from ``text``: ``20``, ``20.0`` and ``1e5`` are integers, ``2.5`` is not.

    Parsed exactly (``decimal``), so a large count never loses digits to float rounding.
    ValueError (naming ``name`` when given) otherwise.
    """
    try:
        value = decimal.Decimal(text.strip())
    except (decimal.InvalidOperation, AttributeError):
        raise ValueError(f"{_prefix(name)}{text!r} is not an integer") from None
    if not value.is_finite() or value != value.to_integral_value():
        raise ValueError(f"{_prefix(name)}{text!r} is not an integer")
    if value.adjusted() > MAX_INT_DIGITS:  # every count and seed of the model fits far below
        raise ValueError(f"{_prefix(name)}{text!r} is too large an integer")
    return int(value)


def parse_point(text: str, dims: int, name: str | None = None) -> tuple[float, ...]:
    """``dims`` comma-separated finite numbers, e.g. ``"75,75,60"``."""
    parts = text.split(",")
    if len(parts) != dims:
        axes = ",".join("XYZ"[:dims])
        raise ValueError(f"{_prefix(name)}expected {dims} comma-separated numbers {axes}, got {text!r}")
    return tuple(parse_float(p, name) for p in parts)


def read_sbs_csv(path: str | Path) -> np.ndarray:
    """SBS ground positions (M, 2), m, from a CSV file with a header naming columns ``x`` and ``y``.

    Other columns are ignored; blank lines are skipped. OSError if the file is
    unreadable, ValueError naming the file and line for malformed content.
    """
    path = Path(path)
    with open(path, newline="") as fh:
        numbered = [(n, r) for n, r in enumerate(csv.reader(fh), start=1)]
    rows = [(n, r) for n, r in numbered if any(c.strip() for c in r)]
    if not rows:
        raise ValueError(f"{path}: empty SBS file; expected a header x,y and one row per SBS")
    header = [c.strip().lower() for c in rows[0][1]]
    if "x" not in header or "y" not in header:
        raise ValueError(f"{path}:{rows[0][0]}: header must name columns x and y, got {','.join(rows[0][1])!r}")
    ix, iy = header.index("x"), header.index("y")
    points = []
    for n, r in rows[1:]:
        if len(r) <= max(ix, iy):
            raise ValueError(f"{path}:{n}: expected columns x and y, got {','.join(r)!r}")
        points.append((parse_float(r[ix], f"{path}:{n} x"), parse_float(r[iy], f"{path}:{n} y")))
    if not points:
        raise ValueError(f"{path}: no SBS rows after the header")
    return np.array(points, dtype=float)


def resolve_sbs(
    scenario: Scenario,
    sbs: Sequence[str] | None = None,
    sbs_file: str | Path | None = None,
    random_m: int | None = None,
    topology_seed: int = 0,
) -> np.ndarray:
    """The SBS positions (M, 2) from exactly one of: ``X,Y`` strings, a CSV file, or ``random_m`` seeded SBSs."""
    given = [s is not None for s in (sbs, sbs_file, random_m)]
    if sum(given) != 1:
        raise ValueError("give the SBSs by exactly one of --sbs X,Y (repeatable), --sbs-file FILE or --random M")
    if sbs is not None:
        return np.array([parse_point(s, 2, "--sbs") for s in sbs], dtype=float)
    if sbs_file is not None:
        return read_sbs_csv(sbs_file)
    assert random_m is not None  # exactly one of the three was given
    return random_topology(scenario, random_m, topology_seed)
