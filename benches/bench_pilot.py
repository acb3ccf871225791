"""How long one decision of the shipped pilot takes (issue 9: < 1 ms).

    python benches/bench_pilot.py [--repeat 2000]

Times, in one process on the same observations: ``pilot.act`` (the numpy forward pass),
building the observation from the UAV state (``thzcore.observation.full_observation``),
and the observation's outage call (the env's quadrature at rtol 1e-2), which a pilot
flying outside the env needs once per step; the decision that scores the
candidates under the learned hover value (the first after a topology change; later ones
reuse its answer) on 20 held-out topologies of 3-6 SBSs, wall and CPU time, with the Rust
value (the whole decision in one call, ``thzcore._core.HoverValue.best_candidate``) and with
the numpy reference it replaced (``thzcore.hover_value.NumpyReference``, scored by the
Python loop), interleaved per topology; and, for scale, the oracle's ``thzcore.optimum``
on one topology. Prints medians and the machine's load average.

Since the decision is dealt out over the first calls after a change (``pilot.act``, at
most ``thzcore.pilot.FIRST_DECISION_POINTS`` = 80 points of the hover value in the first
call, ``DECISION_POINTS`` = 128 in each later one), it also times those first calls
(``ANYTIME_CALLS``) against the one-shot decision (``act(obs, anytime=False)``), interleaved
per topology. Measured (``--repeat 500``, load average 2.5, 09:14 UTC): the slowest of the
first calls after a change 0.460 ms median, 0.656 ms p99, 1.30 ms max wall (the first call
0.438 ms median, 0.630 max; the later ones 0.322, 1.30 max) against 1.46 ms median, 2.20
ms max for the one-shot decision in the same run, 3.15x per change (min 1.18x); the one-shot
scoring call alone 1.28 ms (numpy reference 9.0 ms, 6.9x); ``pilot.act`` of a topology
already decided 0.045 ms (the actor no longer runs then; 0.056 ms for the actor alone).
The held-out flights themselves: ``benches/bench_decision_flights.py``.

Before (the one-shot decision in ``pilot.act``), ``--repeat 500``, load average 6.9 on
2 cores, shared: the scoring decision
1.43 ms median, 6.1 ms max wall (CPU 1.38 ms, 2.2 ms) against 16.4 ms for the numpy
reference, 11.3x per topology at the median (8.3x in a run at load 5.4; 3.6x with the
previous Rust value, one value call per stage); ``pilot.act`` 0.12 ms, the observation's
outage call 0.36 ms. Two runs at load 1.5-1.6: 1.91 ms against 13.2-15.3 ms (7.4-8.0x),
with every other figure 1.6-2x slower too (the shared machine): compare ratios. Instruction
counts of the decision alone: ``benches/hover_decision.rs``.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

import thzcore
import thzcore.pilot
from thzcore.evaluation import start_point, topology
from thzcore.observation import full_observation
from thzcore.outage import REWARD_QUADRATURE_RTOL


def median_time(fn, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def _scoring(pilot: thzcore.pilot.Pilot, sc: thzcore.Scenario, rounds: int = 5) -> dict[str, np.ndarray]:
    """Wall and CPU ms of the candidates' scoring, per held-out topology 1000-1019 (the
    median of ``rounds`` calls each), Rust value and numpy reference interleaved."""
    from thzcore.hover_value import NumpyReference, best_candidate

    assert pilot.value is not None
    values = {"rust": pilot.value, "numpy": NumpyReference(pilot.value)}
    out: dict[str, list[tuple[float, float]]] = {name: [] for name in values}
    for seed in range(1000, 1020):
        sbs = topology(sc, seed)
        for name, value in values.items():
            runs = []
            for _ in range(rounds):
                t0, c0 = time.perf_counter(), time.process_time()
                best_candidate(value, sbs, extra=start_point(sc)[None, :])  # type: ignore[arg-type]
                runs.append(((time.perf_counter() - t0) * 1e3, (time.process_time() - c0) * 1e3))
            out[name].append((float(np.median([r[0] for r in runs])), float(np.median([r[1] for r in runs]))))
    return {name: np.array(v) for name, v in out.items()}


def _observation_of(sc: thzcore.Scenario, sbs: np.ndarray, pilot: thzcore.pilot.Pilot) -> np.ndarray:
    """The observation at the start point, at rest, on topology ``sbs``."""
    pos = start_point(sc)
    slots = np.zeros((sc.m_u, 2))
    slots[: len(sbs)] = sbs
    active = np.zeros(sc.m_u, dtype=bool)
    active[: len(sbs)] = True
    per_link = thzcore.outage(sc, pos, sbs, method="quadrature", rtol=REWARD_QUADRATURE_RTOL).per_link
    return full_observation(sc, pos, np.zeros(3), slots, active, per_link, pos if pilot.with_target else None)


ANYTIME_CALLS = 6
"""Calls timed after a change: a decision of 3-6 SBSs ends within five at 128 points a call."""


def _anytime(pilot: thzcore.pilot.Pilot, sc: thzcore.Scenario, rounds: int = 5) -> dict[str, np.ndarray]:
    """Wall ms of ``pilot.act`` right after a topology change, per held-out topology
    1000-1019 and round: the first ``ANYTIME_CALLS`` calls of the anytime decision (at most
    ``thzcore.pilot.DECISION_POINTS`` points a call, as :meth:`thzcore.pilot.Pilot.act`
    flies) and the one-shot decision
    (``act(obs, anytime=False)``), interleaved per topology and round."""
    calls, oneshot = [], []
    for seed in range(1000, 1020):
        obs = _observation_of(sc, topology(sc, seed), pilot)
        for _ in range(rounds):
            pilot.forget()
            row = []
            for _ in range(ANYTIME_CALLS):
                t0 = time.perf_counter()
                pilot.act(obs)
                row.append((time.perf_counter() - t0) * 1e3)
            calls.append(row)
            pilot.forget()
            t0 = time.perf_counter()
            pilot.act(obs, anytime=False)
            oneshot.append((time.perf_counter() - t0) * 1e3)
    return {"calls": np.array(calls), "oneshot": np.array(oneshot)}


def _spread(a: np.ndarray) -> str:
    return f"median {np.median(a):.3f} p99 {np.quantile(a, 0.99):.3f} max {np.max(a):.3f}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=2000)
    args = ap.parse_args()
    sc = thzcore.Scenario()
    pilot = thzcore.pilot.load()
    sbs = topology(sc, 1001)
    pos, vel = start_point(sc), np.zeros(3)
    m = sc.m_u
    slots = np.zeros((m, 2))
    slots[: len(sbs)] = sbs
    active = np.zeros(m, dtype=bool)
    active[: len(sbs)] = True
    per_link = thzcore.outage(sc, pos, sbs, method="quadrature", rtol=REWARD_QUADRATURE_RTOL).per_link
    target = pos if pilot.with_target else None
    obs = full_observation(sc, pos, vel, slots, active, per_link, target)
    load = os.getloadavg()
    act = median_time(lambda: pilot.act(obs), args.repeat)
    build = median_time(lambda: full_observation(sc, pos, vel, slots, active, per_link, target), args.repeat)
    observe = median_time(
        lambda: thzcore.outage(sc, pos, sbs, method="quadrature", rtol=REWARD_QUADRATURE_RTOL),
        max(20, args.repeat // 10),
    )
    scoring = _scoring(pilot, sc) if pilot.value is not None else None
    anytime = _anytime(pilot, sc) if pilot.value is not None else None
    actor = median_time(lambda: pilot.actor_act(obs), args.repeat)
    t0 = time.perf_counter()
    thzcore.optimum(sc, sbs, start=pos, seed=0, method="quadrature")
    oracle = time.perf_counter() - t0
    print(f"load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f} (2 cores)")
    print(f"pilot.act, a topology decided:         {act * 1e3:8.3f} ms")
    print(f"  its actor alone:                     {actor * 1e3:8.3f} ms")
    if scoring is not None:
        for name, label in (("rust", "Rust value"), ("numpy", "numpy reference")):
            wall, cpu = scoring[name][:, 0], scoring[name][:, 1]
            print(
                f"scoring decision ({label}), ms: wall median {np.median(wall):.3f} max {np.max(wall):.3f}; "
                f"CPU median {np.median(cpu):.3f} max {np.max(cpu):.3f}"
            )
        ratio = scoring["numpy"][:, 0] / scoring["rust"][:, 0]
        print(f"  numpy / Rust wall per topology: median {np.median(ratio):.1f}x, min {np.min(ratio):.1f}x")
    if anytime is not None:
        calls, oneshot = anytime["calls"], anytime["oneshot"]
        print(
            f"pilot.act after a change, anytime (<= {thzcore.pilot.FIRST_DECISION_POINTS} points, then "
            f"<= {thzcore.pilot.DECISION_POINTS} a call; the first {calls.shape[1]} calls), ms:"
        )
        print(f"  every call:   {_spread(calls)}")
        print(f"  first call:   {_spread(calls[:, 0])}")
        print(f"  later calls:  {_spread(calls[:, 1:])}")
        print(f"  slowest call of each change: {_spread(calls.max(axis=1))}")
        print(f"pilot.act after a change, one-shot (anytime=False), ms: {_spread(oneshot)}")
        ratio = oneshot / calls.max(axis=1)
        print(
            f"  one-shot / slowest anytime call, per change: median {np.median(ratio):.2f}x, min {np.min(ratio):.2f}x"
        )
    print(f"observation from the state:            {build * 1e3:8.3f} ms")
    print(f"observation's outage call (quadrature): {observe * 1e3:8.3f} ms")
    print(f"one decision, all of the above:        {(act + build + observe) * 1e3:8.3f} ms")
    print(f"for scale, thzcore.optimum (quadrature): {oracle:8.2f} s = {oracle / act:.0f} decisions")


if __name__ == "__main__":
    main()
