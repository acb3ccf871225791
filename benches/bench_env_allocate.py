"""What a step of the full env costs with ``allocate=`` (issue 10), against ``allocate=None``
in the same process, on the same seeded episodes and actions.

    python benches/bench_env_allocate.py [--steps 300]

Prints ms per step, the ratio to the plain step and the all-link quadrature evaluations
per step (the plain step makes one).
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from thzcore.envs.full import UavThzEnv


def run(allocate: str | None, steps: int) -> tuple[float, float]:
    env = UavThzEnv(allocate=allocate)
    env.reset(seed=0)
    rng = np.random.default_rng(1)
    evaluations = []
    t0 = time.perf_counter()
    for _ in range(steps):
        _, _, _, truncated, info = env.step(rng.uniform(-1.0, 1.0, 3).astype(np.float32))
        evaluations.append(info.get("allocation_evaluations", 1))
        if truncated:
            env.reset()
    return (time.perf_counter() - t0) / steps, float(np.mean(evaluations))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--steps", type=int, default=300)
    args = ap.parse_args()
    print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores; {args.steps} steps each")
    base, _ = run(None, args.steps)
    print(f"{'allocate':<12} {'ms/step':>8} {'x plain':>8} {'evals/step':>11}")
    print(f"{'None':<12} {base * 1e3:>8.2f} {1.0:>8.1f} {1.0:>11.1f}")
    for allocate in ("power", "size", "power,size"):
        t, ev = run(allocate, args.steps)
        print(f"{allocate:<12} {t * 1e3:>8.2f} {t / base:>8.1f} {ev:>11.1f}")


if __name__ == "__main__":
    main()
