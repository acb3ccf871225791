"""Step cost of the Gymnasium envs, split into the core's outage call and the Python around it.

Run: ``.venv/bin/python benches/bench_env.py [--steps 2000] [--copies 8 32]``.

For the full variant with 6 SBSs (random actions from a fixed seed), in one run:

* ``UavThzEnv.step``: wall time per step, the time spent in the env's outage call during
  those steps (``evaluate``: the core plus its thin wrapper) and the difference, the Python
  of the step (motion, topology, observation, info);
* the same steps with the outage call replaced by a fixed result, timed by CPU time
  (``time.process_time``: the Python alone, one thread, little affected by other jobs);
* ``UavThzVectorEnv``: wall time per copy-step, the batched core call's share, the rest;
  and the Python alone by CPU time as above, through gymnasium's ``step`` (whose ``info``
  gymnasium batches copy by copy) and through ``step_lists`` (what the SB3 VecEnv calls).

The load average is printed: on a shared machine wall times follow it.
"""

from __future__ import annotations

import argparse
import os
import time
from typing import Any

import numpy as np

import thzcore
from thzcore.envs import UavThzEnv, UavThzVectorEnv
from thzcore.outage import REWARD_SAMPLES


def _scenario() -> thzcore.Scenario:
    # m_s_min = m_u = 6: every topology (initial and after each change) has 6 SBSs
    return thzcore.Scenario(m_s_min=6)


class _Timed:
    """Wraps a callable and sums the wall time spent in it."""

    def __init__(self, fn: Any) -> None:
        self.fn, self.total = fn, 0.0

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        t0 = time.perf_counter()
        try:
            return self.fn(*args, **kwargs)
        finally:
            self.total += time.perf_counter() - t0


def bench_single(steps: int, method: str) -> dict[str, float]:
    env = UavThzEnv(_scenario(), horizon_changes=10**6, outage_method=method)
    env.reset(seed=0)
    actions = np.random.default_rng(0).uniform(-1, 1, (steps, 3)).astype(np.float32)
    for a in actions[:50]:  # warm-up (thread pool, caches)
        env.step(a)
    timed = _Timed(env.evaluate)
    env.evaluate = timed  # type: ignore[method-assign]
    t0 = time.perf_counter()
    for a in actions:
        env.step(a)
    per_step = (time.perf_counter() - t0) / steps
    fixed = env.last_result
    env.evaluate = lambda *job: fixed  # type: ignore[method-assign]
    c0 = time.process_time()
    for a in actions:
        env.step(a)
    python_cpu = (time.process_time() - c0) / steps
    return {"step": per_step, "core": timed.total / steps, "python_cpu": python_cpu}


def bench_vector(steps: int, copies: int, method: str) -> dict[str, float]:
    vec = UavThzVectorEnv(copies, outage_seed=0, scenario=_scenario(), horizon_changes=10**6, outage_method=method)
    vec.reset(seed=0)
    actions = np.random.default_rng(1).uniform(-1, 1, (steps, copies, 3)).astype(np.float32)
    for a in actions[:20]:
        vec.step(a)
    timed = _Timed(vec._evaluate)
    vec._evaluate = timed  # type: ignore[method-assign]
    t0 = time.perf_counter()
    for a in actions:
        vec.step(a)
    n = steps * copies
    out = {"step": (time.perf_counter() - t0) / n, "core": timed.total / n}
    fixed = [env.last_result for env in vec.envs]
    vec._evaluate = lambda jobs, owners=None: [fixed[0]] * len(jobs)  # type: ignore[method-assign]
    for name, step in (("python_cpu", vec.step), ("python_cpu_lists", vec.step_lists)):
        c0 = time.process_time()
        for a in actions:
            step(a)
        out[name] = (time.process_time() - c0) / n
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=2000)
    parser.add_argument("--copies", type=int, nargs="+", default=[8, 32])
    parser.add_argument("--methods", nargs="+", default=["quadrature", "mc"], choices=["quadrature", "mc"])
    args = parser.parse_args()
    print(f"load average at start {os.getloadavg()[0]:.2f} ({os.cpu_count()} cores)")
    for method in args.methods:
        s = bench_single(args.steps, method)
        what = f"{REWARD_SAMPLES} draws" if method == "mc" else "default tolerance"
        print(f"full variant, 6 SBSs, outage method {method} ({what}), {args.steps} random-action steps:")
        print(
            f"  UavThzEnv.step            {s['step'] * 1e3:.3f} ms/step = outage call {s['core'] * 1e3:.3f}"
            f" + the rest {(s['step'] - s['core']) * 1e3:.3f}"
        )
        print(
            f"  the step's Python alone (outage call replaced by a fixed result): CPU time"
            f" {s['python_cpu'] * 1e3:.3f} ms/step"
        )
        for copies in args.copies:
            vsteps = max(1, args.steps // copies)
            v = bench_vector(vsteps, copies, method)
            print(
                f"  UavThzVectorEnv x{copies:<4d}    {v['step'] * 1e3:.3f} ms/copy-step = batched outage call"
                f" {v['core'] * 1e3:.3f} + the rest {(v['step'] - v['core']) * 1e3:.3f} ({vsteps} steps)"
            )
            print(
                f"    its Python alone (outage call replaced by fixed results): CPU time {v['python_cpu'] * 1e3:.3f}"
                f" ms/copy-step (gymnasium step, batched infos), {v['python_cpu_lists'] * 1e3:.3f} (step_lists, SB3's)"
            )
    print(f"load average at end {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
