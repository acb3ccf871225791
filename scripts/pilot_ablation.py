"""The pilot's ablation table: train each design variant of the full variant with the same
budget and judge it on the same held-out topologies against the oracle.

    python scripts/pilot_ablation.py [--variants all] [--timesteps 60000] [--topologies 20]
                                     [--seeds 0] [--out runs/ablation]

Each variant is ``FullConfig()`` with a few fields changed (``VARIANTS``); every run is
``thzcore.train.full.train_full`` with its seed, judged by ``thzcore.evaluation.judge``
(from the area centre at rest, 60 s, hover against ``thzcore.optimum``). Writes
``ablation.json`` and ``ablation.md`` (wall and CPU time of every training, and the
machine's load average while it ran).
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
from thzcore.train.config import FullConfig
from thzcore.train.full import train_full

PLAIN_TD3: dict[str, Any] = {"demonstrations": 0, "actor_inputs": "full", "hover_value_topologies": 0}
"""The design before the oracle demonstrations: the base of the variants measured then."""
VARIANTS: dict[str, dict[str, Any]] = {
    "chosen": {},
    "the actor's own waypoint (no hover value)": {"hover_value_topologies": 0},
    "full-observation actor with demonstrations": {"actor_inputs": "full", "hover_value_topologies": 0},
    "chosen before the demonstrations": PLAIN_TD3,
    "topology-only actor": {**PLAIN_TD3, "actor_inputs": "topology"},
    "plain critic": {**PLAIN_TD3, "critic": "plain"},
    "no shaping": {**PLAIN_TD3, "shaping": False},
    "flat encoder": {**PLAIN_TD3, "encoder": "flat"},
    "no jumps in the exploration": {**PLAIN_TD3, "exploration_jump": 0.0},
    "velocity action": {**PLAIN_TD3, "action": "velocity", "critic": "plain", "shaping": False},
    "acceleration action": {**PLAIN_TD3, "action": "acceleration", "critic": "plain", "shaping": False},
}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--variants", default="all", help="comma-separated names of VARIANTS, or all")
    ap.add_argument("--timesteps", type=int, default=60_000)
    ap.add_argument("--topologies", type=int, default=20)
    ap.add_argument("--seeds", default="0", help="comma-separated training seeds")
    ap.add_argument("--out", default="runs/ablation")
    args = ap.parse_args()
    names = list(VARIANTS) if args.variants == "all" else [v.strip() for v in args.variants.split(",")]
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    sc = thzcore.Scenario()
    oracle = evaluation.OracleCache(sc, out / "oracle.json")
    seeds = evaluation.HELD_OUT_SEEDS[: args.topologies]
    results_path = out / "ablation.json"
    results = json.loads(results_path.read_text()) if results_path.exists() else {}
    for name in names:
        for seed in (int(s) for s in args.seeds.split(",")):
            key = f"{name} | seed {seed}"
            if key in results:
                continue
            cfg = FullConfig(total_timesteps=args.timesteps).replace(**VARIANTS[name])
            run_dir = out / name.replace(" ", "_").replace(",", "") / f"seed{seed}"
            load0 = os.getloadavg()[0]
            t0 = time.perf_counter()
            summary = train_full(sc, cfg, seed=seed, run_dir=run_dir, progress=False)
            load1 = os.getloadavg()[0]
            rows = evaluation.judge(pilot.load(run_dir), sc, seeds, oracle, with_refinement=True)
            s = evaluation.summary(rows)
            results[key] = {
                "variant": name,
                "seed": seed,
                "changes": VARIANTS[name],
                "timesteps": summary["timesteps"],
                "train_wall_s": summary["wall_s"],
                "train_cpu_s": summary["cpu_s"],
                "load_average": [load0, load1],
                "summary": s,
                "rows": [r.to_dict() for r in rows],
            }
            results_path.write_text(json.dumps(results, indent=1))
            hov, ref, settle = s["hover_over_oracle"], s["refined_over_oracle"], s["settle_over_bound"]
            print(
                f"{key}: hover/oracle median {hov['median']:.3f} p90 {hov['p90']:.3f}, "
                f"refined median {ref['median']:.3f}, settle/bound {settle['median']:.2f}, "
                f"train {summary['wall_s']:.0f} s wall / {summary['cpu_s']:.0f} s CPU "
                f"({time.perf_counter() - t0:.0f} s total)",
                flush=True,
            )
    lines = [
        "| variant | seed | steps | train wall (s) | train CPU (s) | hover/oracle median | p90 "
        "| + refinement median | p90 | settle/bound median |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in results.values():
        s = r["summary"]
        lines.append(
            f"| {r['variant']} | {r['seed']} | {r['timesteps']} | {r['train_wall_s']:.0f} | {r['train_cpu_s']:.0f} | "
            f"{s['hover_over_oracle']['median']:.3f} | {s['hover_over_oracle']['p90']:.3f} | "
            f"{s['refined_over_oracle']['median']:.3f} | {s['refined_over_oracle']['p90']:.3f} | "
            f"{s['settle_over_bound']['median']:.2f} |"
        )
    by_variant: dict[str, list] = {}
    for r in results.values():
        by_variant.setdefault(r["variant"], []).append(r["summary"]["hover_over_oracle"]["median"])
    lines.append("")
    for v, meds in by_variant.items():
        if len(meds) > 1:
            lines.append(f"{v}: median over seeds {np.median(meds):.3f} (range {min(meds):.3f}-{max(meds):.3f})")
    (out / "ablation.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
