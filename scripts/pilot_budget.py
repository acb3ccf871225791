"""The pilot's learning curve over the training budget, from one run:

    python scripts/pilot_budget.py train --steps 2000,4000,...,150000 [--seed 0] [--out runs/pilot-budget]
    python scripts/pilot_budget.py judge [--out runs/pilot-budget] [--topologies 50] [--oracle ORACLE.json]

``train`` trains ``thz train --variant full`` (``FullConfig()`` with ``total_timesteps`` the
largest of ``--steps``, the same model, env, seeds and ``learn`` call as
:func:`thzcore.train.full.train_full`) and writes ``pilot-<steps>.npz`` at every budget of
``--steps``. The learning rate is constant and nothing in the run depends on the total
budget, and the snapshot is taken after the gradient steps of its last env step
(:class:`thzcore.train.full.PilotSnapshots`), so ``pilot-<N>.npz`` is the pilot
``thz train --variant full --total-timesteps N`` gives, bit for bit (tested). ``judge`` flies every
snapshot zero-shot over the held-out topologies (no refinement) and writes
``curve.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path
from typing import Any

import numpy as np

import thzcore
from thzcore import evaluation, pilot


def train(args: argparse.Namespace) -> None:
    from thzcore.train.config import FullConfig
    from thzcore.train.export import export_pilot
    from thzcore.train.full import PilotSnapshots, make_training

    steps = sorted(int(s) for s in args.steps.split(","))
    sc = thzcore.Scenario()
    cfg = FullConfig(total_timesteps=steps[-1])
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    _, model = make_training(sc, cfg, args.seed)
    t0, c0 = time.perf_counter(), time.process_time()
    log: list[dict[str, Any]] = []

    def snapshot(n: int) -> None:
        used = {"wall_s": time.perf_counter() - t0, "cpu_s": time.process_time() - c0}
        meta = {
            "training": {"seed": args.seed, "timesteps": n, "config": cfg.replace(total_timesteps=n).to_dict(), **used}
        }
        export_pilot(model, out / f"pilot-{n}.npz", sc, cfg.action, cfg.geometry, meta)
        log.append({"steps": n, **used, "load_average": os.getloadavg()})
        (out / "train_log.json").write_text(json.dumps(log, indent=1))
        print(f"{n} steps: {used['wall_s']:.0f} s wall, {used['cpu_s']:.0f} s CPU", flush=True)

    model.learn(
        total_timesteps=cfg.total_timesteps, callback=[PilotSnapshots(steps, snapshot)], reset_num_timesteps=False
    )


def judge(args: argparse.Namespace) -> None:
    sc = thzcore.Scenario()
    out = Path(args.out)
    files = sorted(out.glob("pilot-*.npz"), key=lambda p: int(p.stem.split("-")[1]))
    if args.include_untrained:
        files = [Path(args.include_untrained), *files]
    curve = []
    for f in files:
        pil = pilot.load(f)
        oracle = evaluation.OracleCache(sc, Path(args.oracle), pil.geometry)
        rows = evaluation.judge(pil, sc, evaluation.HELD_OUT_SEEDS[: args.topologies], oracle, with_refinement=False)
        ratios = np.array([r.ratio for r in rows])
        entry = {
            "pilot": f.name,
            "steps": pil.meta.get("training", {}).get("timesteps"),
            "median": float(np.median(ratios)),
            "p90": float(np.quantile(ratios, 0.9)),
            "max": float(ratios.max()),
            "mean_hover": float(np.mean([r.hover_outage for r in rows])),
        }
        curve.append(entry)
        print(json.dumps(entry), flush=True)
    (out / "curve.json").write_text(json.dumps(curve, indent=1))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    t = sub.add_parser("train")
    t.add_argument("--steps", required=True)
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--out", default="runs/pilot-budget")
    j = sub.add_parser("judge")
    j.add_argument("--out", default="runs/pilot-budget")
    j.add_argument("--topologies", type=int, default=evaluation.HELD_OUT_COUNT)
    j.add_argument("--oracle", default="runs/pilot-results/oracle.json")
    j.add_argument("--include-untrained", default=None, help="another pilot file to judge first")
    args = ap.parse_args()
    train(args) if args.cmd == "train" else judge(args)


if __name__ == "__main__":
    main()
