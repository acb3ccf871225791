"""Writes the inputs of `benches/hover_decision.rs`: the shipped pilot's hover value and
the held-out topologies 1000-1019 with the start point, as plain numbers.

    python benches/hover_decision_inputs.py runs/hover_decision.txt
"""

from __future__ import annotations

import sys

import numpy as np

import thzcore
import thzcore.pilot
from thzcore.evaluation import start_point, topology
from thzcore.hover_value import ALTITUDES, GRID_XY, POLISH_STARTS, POLISH_STEPS_M


def main() -> None:
    sc = thzcore.Scenario()
    value = thzcore.pilot.load().value
    assert value is not None
    s = value.snr
    lines = [
        f"snr {s.log_c0!r} {s.k_abs!r} {s.los_a!r} {s.los_b!r} {s.n_uav}",
        f"box {s.box[0]!r} {s.box[1]!r} {s.box[2]!r}",
        f"grid {GRID_XY}",
        "altitudes " + " ".join(repr(z) for z in ALTITUDES),
        f"starts {POLISH_STARTS}",
        "steps " + " ".join(repr(z) for z in POLISH_STEPS_M),
    ]
    for name, layers in (("pair", value.pair), ("link", value.link)):
        for w, b in layers:
            flat = " ".join(repr(float(x)) for x in np.concatenate([w.ravel(), b]))
            lines.append(f"{name} {w.shape[0]} {w.shape[1]} {flat}")
    start = " ".join(repr(float(x)) for x in start_point(sc))
    for seed in range(1000, 1020):
        lines.append(f"topology {start} " + " ".join(repr(float(x)) for x in topology(sc, seed).ravel()))
    with open(sys.argv[1], "w") as f:
        f.write("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
