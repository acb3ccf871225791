"""How well the env's batched outage call keeps the cores busy.

Run: ``.venv/bin/python benches/bench_env_parallel.py``, then again with
``RAYON_NUM_THREADS=1`` for the one-thread baseline.

The states are those of ``benches/bench_env.py``'s flights (6 SBSs, random actions): the
single env's 1000 steps after its 50 warm-up steps, and the vector env x16's 62 steps. They
are recorded once and then sent to the core's ``env_evaluate`` (the envs' call) in batches
of 1 to 64 states, and, for the vector env, in its own batches of 16 (also reordered by
the previous step's cost) or one by one. Printed
per state: wall time, process CPU time (every thread) and their ratio, the cores kept busy
on average (2 at best on 2 cores). A per-state CPU time above the one-thread run's is work
the split adds (synchronisation, spinning workers).

On a shared machine other sessions take cores and the ratio says little; the figures in the
README were taken with this session's scheduling group at nice -20 (see there).
"""

from __future__ import annotations

import os
import time

import numpy as np

import thzcore
from thzcore import _core
from thzcore.envs import UavThzEnv, UavThzVectorEnv

State = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]


def _scenario() -> thzcore.Scenario:
    return thzcore.Scenario(m_s_min=6)


def _state(env: UavThzEnv) -> State:
    position, velocity, _, slots, active = env.outage_state()
    return position.copy(), velocity.copy(), slots.copy(), active.copy()


def single_flight() -> list[State]:
    env = UavThzEnv(_scenario(), horizon_changes=10**6)
    env.reset(seed=0)
    states = []
    for a in np.random.default_rng(0).uniform(-1, 1, (1050, 3)).astype(np.float32):
        env.step(a)
        states.append(_state(env))
    return states[50:]


def vector_flight(copies: int = 16, steps: int = 62) -> list[list[State]]:
    vec = UavThzVectorEnv(copies, outage_seed=0, scenario=_scenario(), horizon_changes=10**6)
    vec.reset_lists(list(range(copies)))
    out = []
    for a in np.random.default_rng(1).uniform(-1, 1, (steps, copies, 3)).astype(np.float32):
        vec.step_lists(a)
        out.append([_state(env) for env in vec.envs])
    return out


def call(sc: thzcore.Scenario, states: list[State]) -> list[int]:
    """The envs' call on ``states``; returns each state's quadrature evaluations."""
    return _core.env_evaluate(
        sc.core,
        np.array([s[0] for s in states]),
        np.array([s[1] for s in states]),
        None,
        np.array([s[2] for s in states]),
        np.array([s[3] for s in states]),
        "quadrature",
        4096,
        0,
        "exact3d",
        1e-2,
    )[5]


def evaluations(sc: thzcore.Scenario, states: list[State]) -> list[int]:
    return call(sc, states)


def timed(sc: thzcore.Scenario, label: str, batches: list[list[State]]) -> None:
    call(sc, batches[0])
    t0, c0 = time.perf_counter(), time.process_time()
    for b in batches:
        call(sc, b)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    n = sum(len(b) for b in batches)
    print(
        f"  {label:28s} wall {wall / n * 1e3:.3f} ms/state, CPU {cpu / n * 1e3:.3f} ms/state,"
        f" cores busy {cpu / wall:.2f}"
    )


def main() -> None:
    sc = _scenario()
    threads = os.environ.get("RAYON_NUM_THREADS", "one per core")
    print(f"load average {os.getloadavg()[0]:.2f}, {os.cpu_count()} cores, core threads: {threads}")
    single = single_flight()
    print("the single env's flight (1000 states):")
    for size in (1, 2, 4, 16, 64):
        timed(sc, f"batches of {size}", [single[k : k + size] for k in range(0, len(single) - size + 1, size)])
    vector = vector_flight()
    print("the vector env x16's flight (62 steps of 16 states):")
    timed(sc, "its batches of 16", vector)
    timed(sc, "one by one", [[s] for step in vector for s in step])
    # the same batches in another order: the copies by the previous step's cost (its
    # evaluations), most expensive first, and that order dealt alternately to the two halves
    cost = [evaluations(sc, step) for step in vector]
    previous = [cost[0], *cost[:-1]]
    by_cost = [sorted(range(len(p)), key=lambda k, p=p: -p[k]) for p in previous]
    timed(sc, "most expensive first", [[step[k] for k in order] for step, order in zip(vector, by_cost, strict=True)])
    dealt = [order[0::2] + order[1::2] for order in by_cost]
    timed(sc, "dealt to the two halves", [[step[k] for k in order] for step, order in zip(vector, dealt, strict=True)])
    print(f"load average at end {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
