"""Wall time of ``thzcore.optimum`` with the grid screen against the exhaustive search, in one run (issue 12).

For each topology (``random_topology(Scenario(), 6, seed)``; seed 1 is what
``thz optimum --random 6 --seed 1`` searches, with search seed 1), runs the search
with its defaults (grid screened with ``screen_samples`` Monte Carlo draws, the large
refinement steps under them) and the exhaustive one (``screen_samples=None``: every
grid point and every refinement step under the search objective), alternately, and
prints both wall times, their ratio, the distance between the two points and the
difference of their search values (the same common random numbers: an exact
comparison) and of their final outages.

Usage: .venv/bin/python benches/bench_optimum.py [--topologies 1 2 3 4 5] [--method mc]
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

import thzcore
from thzcore.optimum import OptimumResult, optimum


def timed(sc: thzcore.Scenario, sbs: np.ndarray, seed: int, method: str, screen: bool) -> tuple[OptimumResult, float]:
    kw = {} if screen else {"screen_samples": None}
    t = time.perf_counter()
    r = optimum(sc, sbs, seed=seed, method=method, **kw)  # type: ignore[arg-type]
    return r, time.perf_counter() - t


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--topologies", type=int, nargs="+", default=[1, 2, 3, 4, 5])
    parser.add_argument("--method", default="mc", choices=["mc", "quadrature"])
    args = parser.parse_args()
    sc = thzcore.Scenario()
    print(f"6 SBSs, method {args.method}, load average at start {os.getloadavg()[0]:.2f}")
    print(" topo  screened s  exhaustive s  ratio  |dp| m   d search    d final")
    ratios = []
    for ts in args.topologies:
        sbs = thzcore.random_topology(sc, 6, ts)
        new, t_new = timed(sc, sbs, ts, args.method, screen=True)
        old, t_old = timed(sc, sbs, ts, args.method, screen=False)
        ratios.append(t_new / t_old)
        dp = float(np.linalg.norm(new.point - old.point))
        print(
            f" {ts:4d}  {t_new:10.2f}  {t_old:12.2f}  {t_new / t_old:5.2f}  {dp:6.2f}  "
            f"{new.search_value - old.search_value:+.2e}  {new.max - old.max:+.2e}"
        )
    print(f"median ratio {np.median(ratios):.2f}; load average at end {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
