"""End-to-end ratio: Rust Monte Carlo outage vs a plain vectorised numpy estimator.

Both estimate the outage of the same 6 links with the same number of draws; the
numpy side draws its own Gaussian fluctuation with numpy's generator. Run after a
release build (`make bench` or `maturin develop --release`):

    python benches/bench_outage.py [--samples 100000] [--repeats 15]

The two are timed alternately (Rust, numpy, Rust, ...) and each keeps its fastest call:
on a shared machine most calls include time the process was not running, and the
alternation gives both the same chances. The ratio is printed for the Rust core on every
core (its default; numpy is single-threaded, OpenBLAS held to one thread) and, from a second process with
``RAYON_NUM_THREADS=1``, on one thread: the per-core ratio, which a busy second core does
not change. The load average is printed with the numbers.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time

# One OpenBLAS thread: the reference is single-threaded numpy, and its batched matmuls gain
# nothing from more (504.97 and 495.57 ms against 492.46 and 511.26 in one sitting), but after
# each of them OpenBLAS's idle workers spin on a core for a while, which the Rust call timed
# next then lacks (two Rust threads, 7.96 and 9.40 ms against 9.91 and 10.72). Set before numpy
# is imported; the one-thread second process inherits it.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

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


def fastest_alternating(fns: list, repeats: int) -> list[float]:
    best = [float("inf")] * len(fns)
    for _ in range(repeats):
        for k, fn in enumerate(fns):
            t0 = time.perf_counter()
            fn()
            best[k] = min(best[k], time.perf_counter() - t0)
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=100_000)
    ap.add_argument("--repeats", type=int, default=15)
    ap.add_argument("--one-run", action="store_true", help="this process only (no one-thread second process)")
    args = ap.parse_args()
    sc = thzcore.Scenario()
    n = args.samples

    rust = thzcore.outage(sc, UAV, SBS, samples=n, seed=1)
    numpy_est = numpy_outage(n, 1, sc.sigma_theta_rad)
    load = os.getloadavg()[0]
    t_rust, t_numpy = fastest_alternating(
        [
            lambda: thzcore.outage(sc, UAV, SBS, samples=n, seed=1),
            lambda: numpy_outage(n, 1, sc.sigma_theta_rad),
        ],
        args.repeats,
    )

    z = np.max(np.abs(rust.per_link - numpy_est) / np.maximum(rust.stderr * np.sqrt(2), 1e-12))
    threads = os.environ.get("RAYON_NUM_THREADS", str(os.cpu_count()))
    print(f"6 links x {n} draws, fastest of {args.repeats} alternating calls, {threads} Rust thread(s)")
    print(f"  rust   {t_rust * 1e3:9.2f} ms")
    print(f"  numpy  {t_numpy * 1e3:9.2f} ms")
    print(f"  ratio  {t_numpy / t_rust:9.1f}x")
    print(f"  estimates agree: max |difference| = {z:.2f} combined standard errors")
    print(f"  load average {load:.1f} -> {os.getloadavg()[0]:.1f}")
    if not args.one_run and "RAYON_NUM_THREADS" not in os.environ:
        sys.stdout.flush()
        cmd = [sys.executable, __file__, "--samples", str(n), "--repeats", str(args.repeats), "--one-run"]
        subprocess.run(cmd, check=True, env={**os.environ, "RAYON_NUM_THREADS": "1"})


if __name__ == "__main__":
    main()
