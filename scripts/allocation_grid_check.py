"""The allocation against exhaustive grids on 2- and 3-link cases: the table of the README.

    python scripts/allocation_grid_check.py

Each row: the best max outage over a full grid (powers ``k/L P_max`` per antenna, every
size combination, or both), the allocation's max outage, their ratio (<= 1.01 required,
< 1 means the allocation beats the grid), the allocation's certified lower bound against
the grid's best (it must not exceed it) and the all-link evaluations each used. The grid
values come from ``thzcore.outage`` (quadrature at the search's tolerance); the same cases
are asserted in ``tests/test_allocate.py``.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from typing import Any

import numpy as np

import thzcore
from thzcore.allocate import DEFAULT_RTOL, DEFAULT_SIZES

UAV = np.array([75.0, 75.0, 60.0])
CLOSE = np.array([[70.0, 75.0], [82.0, 75.0]])
APART = np.array([[60.0, 75.0], [95.0, 80.0]])
COUPLED = (np.array([75.0, 75.0, 80.0]), np.array([[75.0, 75.0], [85.0, 90.0]]))
THREE_UAV = np.array([75.0, 75.0, 70.0])
THREE = np.array([[66.0, 70.0], [86.0, 73.0], [74.0, 92.0]])
EIGHT = (8, 10, 12, 14, 16, 20, 24, 28)


def worst(sc: thzcore.Scenario, uav: np.ndarray, sbs: np.ndarray, pt: Sequence[float], n: Sequence[int]) -> float:
    res = thzcore.outage(sc.replace(pt_w=list(pt), n_uav=list(n)), uav, sbs, method="quadrature", rtol=DEFAULT_RTOL)
    return float(res.max)


def grid(sc: thzcore.Scenario, uav: np.ndarray, sbs: np.ndarray, levels: int | None, sizes: Sequence[int] | None):
    m = len(sbs)
    powers = [[0.01]] * m if levels is None else [[0.01 * k / levels for k in range(1, levels + 1)]] * m
    size_sets = [[20]] * m if sizes is None else [list(sizes)] * m
    best, count = np.inf, 0
    for n in itertools.product(*size_sets):
        for p in itertools.product(*powers):
            best = min(best, worst(sc, uav, sbs, p, n))
            count += 1
    return best, count


def main() -> None:
    two = thzcore.Scenario(m_u=2, m_s_min=1, m_d_max=0)
    three = thzcore.Scenario(m_u=3, m_s_min=1, m_d_max=0)
    cases: list[tuple[str, thzcore.Scenario, np.ndarray, np.ndarray, bool, bool, Any, int | None]] = [
        ("2 links close, power (20 x 20)", two, UAV, CLOSE, True, False, None, 20),
        ("2 links apart, power (20 x 20)", two, UAV, APART, True, False, None, 20),
        ("2 links coupled, power (20 x 20)", two, *COUPLED, True, False, None, 20),
        ("2 links close, size (8..32)^2", two, UAV, CLOSE, False, True, DEFAULT_SIZES, None),
        ("2 links apart, size (8..32)^2", two, UAV, APART, False, True, DEFAULT_SIZES, None),
        ("2 links close, both ({10,12,14,16}^2 x 10^2)", two, UAV, CLOSE, True, True, (10, 12, 14, 16), 10),
        ("3 links, power (12^3)", three, THREE_UAV, THREE, True, False, None, 12),
        ("3 links, size ({8,..,28}^3, 8 sizes)", three, THREE_UAV, THREE, False, True, EIGHT, None),
        ("3 links, both ({10,14,18}^3 x 6^3)", three, THREE_UAV, THREE, True, True, (10, 14, 18), 6),
    ]
    print("| case | grid points | grid best | allocation | allocation / grid | lower bound / grid | evaluations |")
    print("|---|---|---|---|---|---|---|")
    for name, sc, uav, sbs, power, size, sizes, levels in cases:
        a = thzcore.allocate(sc, uav, sbs, power=power, size=size, sizes=sizes)
        best, count = grid(sc, uav, sbs, levels if power else None, sizes if size else None)
        lb = "-" if a.lower_bound is None else f"{a.lower_bound / best:.4f}"
        print(
            f"| {name} | {count} | {best:.5f} | {a.max:.5f} | {a.max / best:.4f} | {lb} | "
            f"{a.evaluations} + {a.link_evaluations} single-link |",
            flush=True,
        )


if __name__ == "__main__":
    main()
