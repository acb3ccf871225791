"""Quadrature call cost against the 4096-draw Monte Carlo call (issue 12), in one run.

On 200 seeded UAV positions over the six SBSs of benches/core.rs (default scenario),
times one 6-link ``thzcore.outage`` call per position with ``method="quadrature"`` at
rtol 1e-2 and 1e-3 and with the 4096-draw Monte Carlo, interleaved position by
position so that machine noise hits every method alike, and prints the per-call
medians and the ratios quadrature / Monte Carlo, with the quadrature's mean number of
single-link SINR evaluations per call (deterministic: the work, free of machine noise). It also times the same 200
positions in one ``outage_many`` call (the quadrature positions entry point), and
checks the actual error of every conditional outage against a rtol = 1e-6 run:
``max |q - q_ref| / (rtol q_ref)`` must stay below 1 and the reported error must
cover it.

Usage: .venv/bin/python benches/bench_quadrature_cost.py [--positions 200] [--repeats 3] [--no-check]
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
import warnings

import numpy as np

import thzcore

SBS = np.array([[77.0, 76.9], [142.3, 45.9], [8.0, 17.1], [116.6, 73.1], [50.3, 124.2], [104.3, 99.2]])
MC_SAMPLES = 4096


def positions(n: int) -> np.ndarray:
    rng = np.random.default_rng(7)
    return np.column_stack([rng.uniform(10, 140, n), rng.uniform(10, 140, n), rng.uniform(40, 120, n)])


def per_call(fn, repeats: int, *args: object) -> float:
    best = float("inf")
    for _ in range(repeats):
        t = time.perf_counter()
        fn(*args)
        best = min(best, time.perf_counter() - t)
    return best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--positions", type=int, default=200)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--no-check", action="store_true", help="skip the accuracy check (the rtol 1e-6 reference)")
    args = parser.parse_args()
    sc = thzcore.Scenario()
    uavs = positions(args.positions)
    load = os.getloadavg()[0]
    times: dict[str, list[float]] = {"quad 1e-2": [], "quad 1e-3": [], "mc 4096": []}
    calls = {
        "quad 1e-2": lambda u: thzcore.outage(sc, u, SBS, method="quadrature", rtol=1e-2),
        "quad 1e-3": lambda u: thzcore.outage(sc, u, SBS, method="quadrature", rtol=1e-3),
        "mc 4096": lambda u: thzcore.outage(sc, u, SBS, samples=MC_SAMPLES, seed=1),
    }
    for u in uavs[:10]:  # warm-up: thread pool, caches
        for fn in calls.values():
            fn(u)
    for u in uavs:
        for name, fn in calls.items():
            times[name].append(per_call(fn, args.repeats, u))
    # single-link SINR evaluations per call (``samples`` counts them per fluctuation point of all links)
    evals = {
        name: statistics.mean(fn(u).samples * len(SBS) for u in uavs) for name, fn in calls.items() if "quad" in name
    }
    batch = per_call(lambda: thzcore.outage_many(sc, uavs, SBS, method="quadrature", rtol=1e-2), args.repeats)
    loop = sum(times["quad 1e-2"])
    mc = statistics.median(times["mc 4096"])
    print(f"{args.positions} positions, 6 links, load average at start {load:.2f}")
    for name, t in times.items():
        med = statistics.median(t)
        work = f", {evals[name]:.0f} single-link SINR evaluations/call" if name in evals else ""
        print(f"  {name:10s} median {med * 1e3:7.3f} ms/call  ({med / mc:.2f}x the 4096-draw Monte Carlo{work})")
    print(f"  outage_many quadrature 1e-2, {args.positions} positions in one call: {batch * 1e3:.1f} ms ")
    print(f"    ({batch / args.positions * 1e3:.3f} ms/position; the per-position loop {loop * 1e3:.1f} ms)")
    if args.no_check:
        return
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the reference must converge
        ref = thzcore.outage_many(sc, uavs, SBS, method="quadrature", rtol=1e-6)
    for rtol in (1e-2, 1e-3):
        res = thzcore.outage_many(sc, uavs, SBS, method="quadrature", rtol=rtol)
        q, qr = res.outage_given_los, ref.outage_given_los
        err = np.abs(q - qr)
        reported = res.stderr / res.p_los
        worst = float(np.max(err / (rtol * qr + 1e-12)))
        uncovered = int(np.sum(err > reported + 1e-12))
        print(f"  rtol {rtol:g}: max actual error / tolerance {worst:.3f}; errors above the reported one: {uncovered}")


if __name__ == "__main__":
    main()
