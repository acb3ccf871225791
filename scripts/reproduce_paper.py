"""Regenerates the paper's results table and figures with one command:

    python scripts/reproduce_paper.py [--topologies 5] [--out runs/reproduce]

For each of N seeded random topologies (docs/model.md#network-dynamics's initial draw from seed k):
Algorithm 1 with the default TD3Config (150 episodes x 10 steps) from the area
centre at mid altitude, the greedy trajectory flown under the kinematic limits,
and the oracle optimum with its two baselines (`thzcore.optimum`), all evaluated
on the same final draws. Writes ``results.json``, ``results.md`` (the table) and
the figures ``fig2_rewards.png``, ``fig3_trajectory.png``, ``fig4_outage_time.png``.
"""

from __future__ import annotations

import argparse
import json
import shutil
import time
from pathlib import Path

import numpy as np

import thzcore
from thzcore import plots
from thzcore.topology import TopologyProcess
from thzcore.train import TD3Config
from thzcore.train.paper_run import run_paper


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--topologies", type=int, default=5)
    ap.add_argument("--first-seed", type=int, default=1)
    ap.add_argument("--out", default="runs/reproduce")
    ap.add_argument("--episodes", type=int, default=None, help="override TD3Config.episodes (default 150)")
    ap.add_argument(
        "--train-seeds",
        type=int,
        default=1,
        help="training seeds per topology (seed k, k + 100, ...); the table shows the first, "
        "results.json the spread over all",
    )
    args = ap.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    sc = thzcore.Scenario()
    cfg = TD3Config() if args.episodes is None else TD3Config(episodes=args.episodes)

    rows, extra = [], []
    for k in range(args.first_seed, args.first_seed + args.topologies):
        sbs = TopologyProcess(sc, np.random.default_rng(k)).active_positions
        for j in range(args.train_seeds):
            seed = k + 100 * j
            t0 = time.perf_counter()
            name = f"topology-{k}" if j == 0 else f"topology-{k}-seed{seed}"
            r = run_paper(sc, sbs, cfg, seed=seed, run_dir=out / name, oracle=True, progress=False)
            r["wall_s"] = time.perf_counter() - t0
            r["seed_set"] = j
            (rows if j == 0 else extra).append(r)
            print(
                f"topology {k}, training seed {seed}: {len(sbs)} SBSs, converged at episode "
                f"{r['convergence_episode']}, hover/oracle {r['oracle']['hover_over_oracle']:.3f}, "
                f"T_ep {r['trajectory_time_s']:.1f} s (bound {r['min_time_bound_s']:.1f} s), {r['wall_s']:.0f} s",
                flush=True,
            )

    def med(key):
        return float(np.median([key(r) for r in rows]))

    summary = {
        "topologies": [r["seed"] for r in rows],
        "median_convergence_episode": med(lambda r: r["convergence_episode"]),
        "median_hover_over_oracle": med(lambda r: r["oracle"]["hover_over_oracle"]),
        "median_last_waypoint_over_oracle": med(lambda r: r["oracle"]["last_waypoint_over_oracle"]),
        "median_trajectory_over_bound": med(lambda r: r["trajectory_time_s"] / max(r["min_time_bound_s"], 1e-9)),
        "median_centroid_best_z_over_oracle": med(lambda r: r["baselines"]["centroid_best_z"]["over_oracle"]),
        "median_centroid_z60_over_oracle": med(lambda r: r["baselines"]["centroid_z60"]["over_oracle"]),
    }
    per_topology = [
        {
            "seed": r["seed"],
            "n_sbs": len(r["sbs"]),
            "convergence_episode": r["convergence_episode"],
            "start_outage": r["start_outage"],
            "hover_outage": r["hover"]["max"],
            "oracle_outage": r["oracle"]["max"],
            "hover_over_oracle": r["oracle"]["hover_over_oracle"],
            "hover_waypoint": r["hover_waypoint"],
            "last_waypoint_over_oracle": r["oracle"]["last_waypoint_over_oracle"],
            "trajectory_time_s": r["trajectory_time_s"],
            "min_time_bound_s": r["min_time_bound_s"],
            "oracle_min_time_s": r["oracle"]["min_time_s"],
            "baselines": r["baselines"],
        }
        for r in rows
    ]
    if extra:
        # The same medians over every training seed: how much of the table is seed luck.
        by_seed: dict = {}
        for r in rows + extra:
            by_seed.setdefault(r["seed_set"], []).append(r)
        summary["per_training_seed_set"] = [
            {
                "seeds": [r["seed"] for r in group],
                "median_hover_over_oracle": float(np.median([r["oracle"]["hover_over_oracle"] for r in group])),
                "median_convergence_episode": float(np.median([r["convergence_episode"] for r in group])),
            }
            for _, group in sorted(by_seed.items())
        ]
    (out / "results.json").write_text(json.dumps({"summary": summary, "per_topology": per_topology}, indent=1))

    lines = [
        "| topology | SBSs | converged (episode) | start | hover | oracle | hover/oracle | last waypoint/oracle "
        "| centroid best z / oracle | centroid 60 m / oracle | T_ep (s) | bound (s) |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for p in per_topology:
        b = p["baselines"]
        lines.append(
            f"| {p['seed']} | {p['n_sbs']} | {p['convergence_episode']} | {p['start_outage']:.4f} | "
            f"{p['hover_outage']:.4f} | {p['oracle_outage']:.4f} | {p['hover_over_oracle']:.3f} | "
            f"{p['last_waypoint_over_oracle']:.3f} | "
            f"{b['centroid_best_z']['over_oracle']:.3f} | {b['centroid_z60']['over_oracle']:.3f} | "
            f"{p['trajectory_time_s']:.1f} | {p['min_time_bound_s']:.1f} |"
        )
    lines.append("")
    lines.append("Medians: " + ", ".join(f"{k} = {v:.3f}" for k, v in summary.items() if isinstance(v, float)))
    for group in summary.get("per_training_seed_set", []):
        lines.append(
            f"Training seeds {group['seeds']}: median hover/oracle {group['median_hover_over_oracle']:.3f}, "
            f"median convergence episode {group['median_convergence_episode']:.0f}"
        )
    (out / "results.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))

    first = out / f"topology-{rows[0]['seed']}"
    shutil.copy(first / "rewards.png", out / "fig2_rewards.png")
    shutil.copy(first / "trajectory.png", out / "fig3_trajectory.png")
    plots.plot_outage_vs_time(
        [
            {
                "times": r["outage_along_flight"]["times"],
                "outage": r["outage_along_flight"]["max"],
                "label": f"topology {r['seed']} ({len(r['sbs'])} SBSs)",
                "oracle": r["oracle"]["max"],
            }
            for r in rows[:3]
        ],
        out / "fig4_outage_time.png",
        title="max outage along the greedy trajectory",
    )


if __name__ == "__main__":
    main()
