"""Step cost of the full variant and its vector env, split into the core's outage call and the
Python around it, against the previous step in the same run.

Run: ``.venv/bin/python benches/bench_env.py [--steps 1000] [--copies 16] [--rounds 3]``.

For the full variant with 6 SBSs (random actions from a fixed seed), in one run, alternating
the two implementations round by round (so that both see the same machine load):

* ``new``: :class:`thzcore.envs.UavThzEnv` / :class:`thzcore.envs.UavThzVectorEnv` (the motion
  in one core call, the outage with the observations' geometry in one batched core call);
* ``previous``: the step before that change (``tests/env_step_reference.py``: the motion in
  Python, one outage result object, observation and info per copy), the same numbers bit for
  bit.

The vector env runs through ``step_lists`` (per-copy infos: what the SB3 VecEnv calls) and
through gymnasium's ``step`` (infos batched by key). For each: wall time per step (per
copy-step for the vector env), the time inside the core's
outage call (the binding included) and the difference, the rest, with the calling thread's CPU
time over those steps outside the core's calls (``time.thread_time`` less its share inside
them, where the calling thread works on the call itself: the rest's CPU time, cache misses
after the core's work included); the CPU time of every thread of the process per step
(``time.process_time``: the core's workers included, their waiting and spinning too); and the
Python alone by CPU
time (``time.process_time``: one thread, little affected by other jobs), with the core's
outage call replaced by its recorded return value (everything else, the wrappers' Python
included, still runs). Ratios new / previous per round, and the load average, are printed:
on a shared machine wall times follow the load.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

import thzcore
import thzcore.envs.outcomes as outcomes_module
from thzcore.envs import UavThzEnv, UavThzVectorEnv

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))
from env_step_reference import ReferenceEnv, ReferenceVectorEnv

outage_module = sys.modules["thzcore.outage"]  # (the package's ``outage`` attribute is the function)
CORE_CALLS = ("env_evaluate", "outage_quadrature", "outage_quadrature_jobs", "outage", "outage_jobs")


def _scenario() -> thzcore.Scenario:
    # m_s_min = m_u = 6: every topology (initial and after each change) has 6 SBSs
    return thzcore.Scenario(m_s_min=6)


class _Core:
    """Stands in for ``thzcore._core`` in the env's modules: times the outage calls, or
    (``replay``) returns the last recorded result of each without calling the core."""

    def __init__(self, real: Any) -> None:
        self.real, self.total, self.thread_cpu, self.replay = real, 0.0, 0.0, False
        self.recorded: dict[str, Any] = {}

    def __getattr__(self, name: str) -> Any:
        fn = getattr(self.real, name)
        if name not in CORE_CALLS:
            return fn

        def call(*args: Any, **kwargs: Any) -> Any:
            if self.replay:
                return self.recorded[name]
            t0, c0 = time.perf_counter(), time.thread_time()
            out = fn(*args, **kwargs)
            self.total += time.perf_counter() - t0
            self.thread_cpu += time.thread_time() - c0
            self.recorded[name] = out
            return out

        return call


def _patched(core: _Core) -> None:
    outcomes_module._core = core  # type: ignore[assignment]
    outage_module._core = core  # type: ignore[assignment]


def bench_single(cls: type[UavThzEnv], steps: int, method: str, core: _Core) -> dict[str, float]:
    env = cls(_scenario(), horizon_changes=10**6, outage_method=method)
    env.reset(seed=0)
    actions = np.random.default_rng(0).uniform(-1, 1, (steps, 3)).astype(np.float32)
    for a in actions[:50]:  # warm-up (thread pool, caches)
        env.step(a)
    core.total, core.thread_cpu, core.replay = 0.0, 0.0, False
    t0, c0, p0 = time.perf_counter(), time.thread_time(), time.process_time()
    for a in actions:
        env.step(a)
    per_step = (time.perf_counter() - t0) / steps
    cpu = (time.process_time() - p0) / steps
    rest_cpu = (time.thread_time() - c0 - core.thread_cpu) / steps
    in_core = core.total / steps
    core.replay = True
    c0 = time.process_time()
    for a in actions:
        env.step(a)
    python_cpu = (time.process_time() - c0) / steps
    core.replay = False
    return {"step": per_step, "core": in_core, "rest_cpu": rest_cpu, "python_cpu": python_cpu, "cpu": cpu}


def bench_vector(
    cls: type[UavThzVectorEnv], steps: int, copies: int, method: str, core: _Core, api: str
) -> dict[str, float]:
    """``api``: ``"step_lists"`` (per-copy infos, SB3's path) or ``"step"`` (gymnasium's, batched infos)."""
    vec = cls(copies, outage_seed=0, scenario=_scenario(), horizon_changes=10**6, outage_method=method)
    vec.reset_lists(list(range(copies)))
    step = getattr(vec, api)
    actions = np.random.default_rng(1).uniform(-1, 1, (steps, copies, 3)).astype(np.float32)
    for a in actions[:20]:
        step(a)
    core.total, core.thread_cpu, core.replay = 0.0, 0.0, False
    t0, c0, p0 = time.perf_counter(), time.thread_time(), time.process_time()
    for a in actions:
        step(a)
    n = steps * copies
    out = {
        "step": (time.perf_counter() - t0) / n,
        "core": core.total / n,
        "rest_cpu": (time.thread_time() - c0 - core.thread_cpu) / n,
        "cpu": (time.process_time() - p0) / n,
    }
    core.replay = True
    c0 = time.process_time()
    for a in actions:
        step(a)
    out["python_cpu"] = (time.process_time() - c0) / n
    core.replay = False
    return out


def _ratios(new: dict[str, float], old: dict[str, float], unit: str) -> str:
    """The new step's figures over the previous step's, measured in the same round."""
    rest = (new["step"] - new["core"]) / (old["step"] - old["core"])
    return (
        f"    new / previous: {unit} {new['step'] / old['step']:.3f}, the rest {rest:.3f},"
        f" Python alone {new['python_cpu'] / old['python_cpu']:.3f}"
    )


def _line(name: str, r: dict[str, float], unit: str) -> str:
    return (
        f"    {name:9s} {r['step'] * 1e3:.3f} ms/{unit} = outage call {r['core'] * 1e3:.3f} + the rest"
        f" {(r['step'] - r['core']) * 1e3:.3f} (CPU {r['rest_cpu'] * 1e3:.3f}); Python alone (CPU)"
        f" {r['python_cpu'] * 1e3:.3f}; CPU of every thread {r['cpu'] * 1e3:.3f}"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=1000)
    parser.add_argument("--copies", type=int, nargs="+", default=[16])
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--methods", nargs="+", default=["quadrature"], choices=["quadrature", "mc"])
    args = parser.parse_args()
    core = _Core(outcomes_module._core)
    _patched(core)
    print(f"load average at start {os.getloadavg()[0]:.2f} ({os.cpu_count()} cores)")
    for method in args.methods:
        print(f"full variant, 6 SBSs, outage method {method}, {args.steps} random-action steps per round:")
        for r in range(args.rounds):
            new = bench_single(UavThzEnv, args.steps, method, core)
            old = bench_single(ReferenceEnv, args.steps, method, core)
            print(f"  round {r + 1}, UavThzEnv.step (load {os.getloadavg()[0]:.2f}):")
            print(_line("new", new, "step"))
            print(_line("previous", old, "step"))
            print(_ratios(new, old, "step"))
            for copies in args.copies:
                vsteps = max(1, args.steps // copies)
                for api in ("step_lists", "step"):
                    new = bench_vector(UavThzVectorEnv, vsteps, copies, method, core, api)
                    old = bench_vector(ReferenceVectorEnv, vsteps, copies, method, core, api)
                    print(
                        f"  round {r + 1}, UavThzVectorEnv x{copies} {api}, {vsteps} steps"
                        f" (load {os.getloadavg()[0]:.2f}):"
                    )
                    print(_line("new", new, "copy-step"))
                    print(_line("previous", old, "copy-step"))
                    print(_ratios(new, old, "copy-step"))
    print(f"load average at end {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
