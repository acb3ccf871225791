"""Writes the outage jobs of a full-variant env flight, for benches/quadrature_instructions.rs.

The flight is the one ``benches/bench_env.py`` times for the single env (6 SBSs, random
actions from seed 0, after its 50 warm-up steps): one line per step,
``ux uy uz sx sy antenna ...`` with every active SBS and its antenna slot. The instruction
count of these calls is the env step's outage cost, free of machine load; their positions
reach the walls and corners of the area, where outages are high, unlike the 200 positions
of ``benches/bench_quadrature_cost.py``.

Usage: .venv/bin/python benches/env_jobs.py [--steps 1000] [--out runs/env_jobs.txt]
"""

from __future__ import annotations

import argparse

import numpy as np

import thzcore
from thzcore.envs import UavThzEnv
from thzcore.envs.full import job_of

WARM_UP = 50


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=1000)
    parser.add_argument("--out", default="runs/env_jobs.txt")
    args = parser.parse_args()
    env = UavThzEnv(thzcore.Scenario(m_s_min=6), horizon_changes=10**6)
    env.reset(seed=0)
    actions = np.random.default_rng(0).uniform(-1, 1, (WARM_UP + args.steps, 3)).astype(np.float32)
    lines: list[str] = []

    def record() -> None:
        position, sbs, slots = job_of(env.outage_state())  # the job of the step's outage call
        cells = [f"{v:.17g}" for v in position]
        cells += [f"{x:.17g} {y:.17g} {int(s)}" for (x, y), s in zip(sbs, slots, strict=True)]
        lines.append(" ".join(cells))

    for a in actions:
        env.step(a)
        record()
    with open(args.out, "w") as f:
        f.write("\n".join(lines[WARM_UP:]) + "\n")
    print(f"{len(lines) - WARM_UP} jobs written to {args.out}")


if __name__ == "__main__":
    main()
