"""The argument checks of the Python layer: what the core does not check itself
(Python-side counts and choices, points in the flight box, TD3Config ranges).

Each raises ValueError naming the argument and its allowed range, TypeError for a
wrong type; values the core takes (samples, seeds, tolerances, scenario fields) are
left to the core, which reports them the same way.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

if TYPE_CHECKING:
    from .scenario import Scenario


def check_int(name: str, value: Any, low: int, high: int) -> int:
    """An integer in ``[low, high]`` (a Python or numpy int; bool and float are refused)."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise TypeError(f"{name} must be an int, got {type(value).__name__} {value!r}")
    number = int(value)
    if not low <= number <= high:
        raise ValueError(f"{name} = {number} is out of range: allowed an integer in [{low}, {high}]")
    return number


def check_float(
    name: str, value: Any, low: float, high: float, low_open: bool = False, high_open: bool = False
) -> float:
    """A finite real number in the interval from ``low`` to ``high`` (ends open as asked)."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise TypeError(f"{name} must be a number, got {type(value).__name__} {value!r}")
    number = float(value)
    ok = (
        math.isfinite(number)
        and (number > low if low_open else number >= low)
        and (number < high if high_open else number <= high)
    )
    if not ok:
        lo, hi = ("(" if low_open else "["), (")" if high_open else "]")
        raise ValueError(f"{name} = {value!r} is out of range: allowed {lo}{low:g}, {high:g}{hi}")
    return number


def check_choice(name: str, value: Any, allowed: tuple[Any, ...]) -> Any:
    """``value`` if it is one of ``allowed``."""
    if value not in allowed:
        raise ValueError(f"{name} = {value!r} is out of range: allowed one of {', '.join(map(repr, allowed))}")
    return value


def finite_array(name: str, value: npt.ArrayLike, shape_text: str) -> npt.NDArray[np.float64]:
    """A float64 copy of ``value``, every entry finite."""
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise TypeError(f"{name} must be a numeric array of shape {shape_text}, got {value!r}") from None
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} = {value!r} is out of range: allowed finite numbers")
    return arr


def check_flight_point(scenario: Scenario, name: str, value: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """A UAV position (3,) inside the flight box ``[0, W]^2 x [h_min, h_max]``, m."""
    p = finite_array(name, value, "(3,)")
    if p.shape != (3,):
        raise ValueError(f"{name} must have shape (3,), got {p.shape}")
    w = scenario.area_m
    if not (0.0 <= p[0] <= w and 0.0 <= p[1] <= w and scenario.h_min <= p[2] <= scenario.h_max):
        raise ValueError(
            f"{name} = {p.tolist()} is out of range: allowed x, y in [0, {w}] m and "
            f"z in [{scenario.h_min}, {scenario.h_max}] m"
        )
    return p
