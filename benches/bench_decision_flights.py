"""Every decision of the shipped pilot in the held-out flights (issue 9: one decision < 1 ms).

    python benches/bench_decision_flights.py [--topologies 50] [--flight-s 60]

Flies the held-out topologies from the area centre at rest, as the evaluation does
(``thzcore.pilot.fly``, which times each ``pilot.act``), twice each, interleaved per
topology in one process: the anytime decision (``pilot.act``: a new topology's decision
dealt out over its first calls, ``thzcore.pilot.DECISION_POINTS`` points each) and the
one-shot decision (``fly(..., anytime=False)``: the whole decision in the first call).
Prints the per-call wall time over every call of every flight (median, p99, max), the
calls that score (the first few of a flight) and the slowest call of each flight, for
both, with the process CPU time of each call (both pool threads, which the machine's
other load does not inflate), their ratio per flight, the hover points' agreement (the two must end at the same
point: the final waypoint is the same bits) and the load average before and after.

Measured (``--topologies 50``, 09:14 UTC, load average 2.5-2.6 on the 2 shared cores;
3000 calls per mode), wall ms (CPU: process time, both threads), median / p99 / max:

| | every call | slowest call of a flight | its CPU | flights all < 1 ms |
|---|---|---|---|---|
| anytime, 2 threads | 0.087 / 0.677 / 6.94 | 0.628 / 5.53 / 6.94 | 0.618 / 0.839 / 0.855 | 43 of 50 |
| one-shot, same run | 0.086 / 1.38 / 5.04 | 1.73 / 4.37 / 5.04 | 1.73 / 3.15 / 3.66 | 5 of 50 |
| anytime, 1 thread | 0.084 / 0.592 / 1.20 | 0.562 / 0.967 / 1.20 | 0.556 / 0.709 / 0.723 | 49 of 50 |
| one-shot, same run | 0.084 / 1.32 / 2.33 | 1.66 / 2.33 / 2.33 | 1.65 / 2.33 / 2.33 | 6 of 50 |

(1 thread: ``RAYON_NUM_THREADS=1``.) One-shot over anytime, the slowest call per flight:
2.54x and 2.85x (median). At load 1.0-1.35 (09:29 UTC): anytime, slowest call of a flight
0.605 / 2.96 / 3.96 wall, 0.600 / 0.808 / 0.838 CPU, 47 of 50 flights all under 1 ms, the
one-shot 1.81 ms median (2.91x); with one thread 0.570 ms, 49 of 50 (3.01x). The wall times
over 1 ms of the anytime decision are preemptions by the machine's other load: the CPU time
of every call stays under 0.9 ms. 39 of the 50 decisions end in the fifth call, 11 in the
fourth; every hover point is the one-shot's to the bit.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import time

import numpy as np

import thzcore
import thzcore.pilot
from thzcore.evaluation import HELD_OUT_SEEDS, start_point, topology


@dataclasses.dataclass(frozen=True)
class _CpuTimed(thzcore.pilot.Pilot):
    """The pilot, with the process CPU time of each ``act`` recorded (both pool threads:
    the machine's other load does not count, its preemptions do not either)."""

    cpu_ms: list[float] = dataclasses.field(default_factory=list, compare=False)

    def act(self, observation, anytime: bool = True):  # type: ignore[no-untyped-def]
        c0 = time.process_time()
        out = super().act(observation, anytime)
        self.cpu_ms.append((time.process_time() - c0) * 1e3)
        return out


def _spread(a: np.ndarray) -> str:
    return f"median {np.median(a):.3f} p99 {np.quantile(a, 0.99):.3f} max {np.max(a):.3f}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--topologies", type=int, default=50)
    ap.add_argument("--flight-s", type=float, default=60.0)
    args = ap.parse_args()
    sc = thzcore.Scenario()
    shipped = thzcore.pilot.load()
    pilot = _CpuTimed(**{f.name: getattr(shipped, f.name) for f in dataclasses.fields(shipped) if f.init})
    if pilot.value is None:
        raise SystemExit("the pilot has no hover value: every decision is its actor's")
    load0 = os.getloadavg()
    modes = {"anytime": True, "one-shot": False}
    times: dict[str, list[np.ndarray]] = {name: [] for name in modes}
    cpu: dict[str, list[np.ndarray]] = {name: [] for name in modes}
    scoring_calls: dict[str, list[int]] = {name: [] for name in modes}
    same_hover = 0
    for seed in HELD_OUT_SEEDS[: args.topologies]:
        sbs = topology(sc, seed)
        ends = []
        for name, anytime in modes.items():
            pilot.cpu_ms.clear()
            f = thzcore.pilot.fly(pilot, sc, sbs, start=start_point(sc), duration_s=args.flight_s, anytime=anytime)
            times[name].append(f.decision_s * 1e3)
            cpu[name].append(np.array(pilot.cpu_ms))
            # the calls that scored: until the waypoint stops changing
            moves = np.flatnonzero(np.any(np.diff(f.actions, axis=0) != 0, axis=1))
            scoring_calls[name].append(int(moves[-1]) + 2 if len(moves) else 1)
            ends.append(f.hover_point)
        same_hover += int(np.array_equal(ends[0], ends[1]))
    load1 = os.getloadavg()
    print(f"load average at the start {load0[0]:.2f} {load0[1]:.2f} {load0[2]:.2f}, at the end {load1[0]:.2f}")
    print(f"{args.topologies} held-out flights of {args.flight_s:g} s each, per mode; pilot.act wall, ms:")
    slowest = {}
    for name in modes:
        per_flight = times[name]
        every = np.concatenate(per_flight)
        first = np.concatenate([t[:4] for t in per_flight])
        slowest[name] = np.array([t.max() for t in per_flight])
        print(f"{name}:")
        print(f"  every call ({len(every)}):           {_spread(every)}")
        print(f"  the first 4 calls of each flight: {_spread(first)}")
        print(f"  slowest call of each flight:      {_spread(slowest[name])}")
        print(f"  calls until the waypoint is final: {np.bincount(scoring_calls[name]).tolist()} (count by calls)")
        print(f"  flights with every call < 1 ms:   {int(np.sum(slowest[name] < 1.0))} of {len(per_flight)}")
        busy = np.concatenate(cpu[name])
        print(f"  CPU ms of a call (both threads): every call {_spread(busy)}")
        print(f"    slowest of each flight: {_spread(np.array([c.max() for c in cpu[name]]))}")
    ratio = slowest["one-shot"] / slowest["anytime"]
    print(f"one-shot / anytime, slowest call per flight: median {np.median(ratio):.2f}x, min {np.min(ratio):.2f}x")
    print(f"flights ending at the same hover point (bits): {same_hover} of {args.topologies}")


if __name__ == "__main__":
    main()
