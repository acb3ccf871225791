"""End-to-end ratio: Rust Monte Carlo outage vs a plain vectorised numpy estimator.

Both estimate the outage of the same 6 links with the same number of draws; the
numpy side draws its own Gaussian fluctuation with numpy's generator. Run after a
release build (`make bench` or `maturin develop --release`):

    python benches/bench_outage.py [--samples 100000] [--repeats 5]
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(__file__))
import numpy_reference as ref
import thzcore

SBS = np.array([[77.0, 76.9], [142.3, 45.9], [8.0, 17.1], [116.6, 73.1], [50.3, 124.2], [104.3, 99.2]])
UAV = np.array([75.0, 75.0, 80.0])


def numpy_outage(samples: int, seed: int, sigma: float) -> np.ndarray:
    rng = np.random.default_rng(seed)
    tx, ty = rng.normal(0.0, sigma, (2, samples))
    return ref.outage(UAV, SBS, tx, ty)


def best_of(fn, repeats: int) -> float:
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=100_000)
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    sc = thzcore.Scenario()
    n = args.samples

    rust = thzcore.outage(sc, UAV, SBS, samples=n, seed=1)
    numpy_est = numpy_outage(n, 1, sc.sigma_theta_rad)
    t_rust = best_of(lambda: thzcore.outage(sc, UAV, SBS, samples=n, seed=1), args.repeats)
    t_numpy = best_of(lambda: numpy_outage(n, 1, sc.sigma_theta_rad), args.repeats)

    z = np.max(np.abs(rust.per_link - numpy_est) / np.maximum(rust.stderr * np.sqrt(2), 1e-12))
    threads = os.environ.get("RAYON_NUM_THREADS", str(os.cpu_count()))
    print(f"6 links x {n} draws, best of {args.repeats}, {threads} threads")
    print(f"  rust   {t_rust * 1e3:9.2f} ms")
    print(f"  numpy  {t_numpy * 1e3:9.2f} ms")
    print(f"  ratio  {t_numpy / t_rust:9.1f}x")
    print(f"  estimates agree: max |difference| = {z:.2f} combined standard errors")


if __name__ == "__main__":
    main()
