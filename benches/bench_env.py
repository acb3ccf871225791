"""Step cost of the Gymnasium envs (issue 4: one full-variant step with 6 SBSs well under 5 ms).

Run: ``.venv/bin/python benches/bench_env.py [--steps 2000] [--copies 8]``.
Prints the mean wall time of one ``step`` of the full variant with 6 SBSs at the default
outage samples (4096), the core's outage call alone for the same job, and the vector env's
time per copy-step. Random actions come from a fixed seed.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import thzcore
from thzcore.envs import UavThzEnv, UavThzVectorEnv
from thzcore.outage import REWARD_SAMPLES


def _scenario() -> thzcore.Scenario:
    # m_s_min = m_u = 6: every topology (initial and after each change) has 6 SBSs
    return thzcore.Scenario(m_s_min=6)


def bench_single(steps: int, method: str) -> tuple[float, float]:
    env = UavThzEnv(_scenario(), horizon_changes=10**6, outage_method=method)
    env.reset(seed=0)
    actions = np.random.default_rng(0).uniform(-1, 1, (steps, 3)).astype(np.float32)
    for a in actions[:50]:  # warm-up (thread pool, caches)
        env.step(a)
    t0 = time.perf_counter()
    for a in actions:
        env.step(a)
    per_step = (time.perf_counter() - t0) / steps
    job = env._job()
    t0 = time.perf_counter()
    for _ in range(steps):
        env.evaluate(*job)
    per_outage = (time.perf_counter() - t0) / steps
    return per_step, per_outage


def bench_vector(steps: int, copies: int, method: str) -> float:
    vec = UavThzVectorEnv(copies, outage_seed=0, scenario=_scenario(), horizon_changes=10**6, outage_method=method)
    vec.reset(seed=0)
    actions = np.random.default_rng(1).uniform(-1, 1, (steps, copies, 3)).astype(np.float32)
    for a in actions[:20]:
        vec.step(a)
    t0 = time.perf_counter()
    for a in actions:
        vec.step(a)
    return (time.perf_counter() - t0) / (steps * copies)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=2000)
    parser.add_argument("--copies", type=int, nargs="+", default=[8, 32])
    parser.add_argument("--methods", nargs="+", default=["quadrature", "mc"], choices=["quadrature", "mc"])
    args = parser.parse_args()
    for method in args.methods:
        per_step, per_outage = bench_single(args.steps, method)
        what = f"{REWARD_SAMPLES} draws" if method == "mc" else "default tolerance"
        print(f"full variant, 6 SBSs, outage method {method} ({what}), {args.steps} random-action steps:")
        print(f"  UavThzEnv.step            {per_step * 1e3:.3f} ms/step")
        print(f"  thzcore.outage at the last position  {per_outage * 1e3:.3f} ms/call")
        for copies in args.copies:
            vsteps = max(1, args.steps // copies)
            per_copy = bench_vector(vsteps, copies, method)
            print(f"  UavThzVectorEnv x{copies:<4d}    {per_copy * 1e3:.3f} ms/copy-step ({vsteps} steps)")


if __name__ == "__main__":
    main()
