"""The dynamic network (``thz fly``): several topology changes in a row.

Algorithm 1 (default): at each change, train on the new topology from the UAV's
current position with the networks carried over, fly the greedy trajectory under
the kinematic limits, hover at its end until the next change. Training is treated
as instantaneous (it is computation, not flight time). A flight that a change
interrupts ends where the UAV is at that moment, and the next one starts there
from rest.

With ``policy_dir`` (a ``thz train --variant full`` run) the trained policy acts
directly in the full env, which carries the topology process itself.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path
from typing import Optional

import numpy as np

from .. import plots
from ..optimum import optimum
from ..outage import outage_many
from ..scenario import Scenario
from ..topology import TopologyProcess
from . import checkpoint
from .algorithm1 import PaperTrainer
from .config import TD3Config
from .paper_run import default_start


def _oracle(scenario, sbs, start, seed, geometry) -> Optional[float]:
    return optimum(scenario, sbs, start=start, seed=seed, geometry=geometry).max


def fly_dynamic(
    scenario: Scenario,
    cfg: TD3Config,
    seed: int,
    changes: int,
    run_dir: Optional[Path],
    start: Optional[np.ndarray] = None,
    policy_dir: Optional[Path] = None,
    oracle: bool = True,
    progress: bool = True,
) -> dict:
    if not 1 <= changes <= 1000:
        raise ValueError(f"changes = {changes} is out of range: allowed [1, 1000]")
    pos = default_start(scenario) if start is None else np.asarray(start, dtype=float)
    if policy_dir is not None:
        rows, segments = _fly_full_policy(scenario, cfg, seed, changes, pos, policy_dir, oracle)
    else:
        rows, segments = _fly_algorithm1(scenario, cfg, seed, changes, pos, run_dir, oracle, progress)
    summary = {"seed": seed, "changes": changes, "policy": "full" if policy_dir else "algorithm1", "segments": segments}
    if run_dir is not None:
        run_dir = Path(run_dir)
        run_dir.mkdir(parents=True, exist_ok=True)
        with open(run_dir / "flight.csv", "w", newline="") as fh:
            w = csv.writer(fh)
            # Per-link outage by UAV antenna slot; a slot without an SBS is left empty.
            w.writerow(
                ["t_s", "topology", "x", "y", "z", "max_outage", *[f"outage_antenna{j}" for j in range(scenario.m_u)]]
            )
            w.writerows(rows)
        series = []
        for seg in segments:
            sel = [r for r in rows if r[1] == seg["topology"]]
            t0 = seg["t_start_s"]
            series.append(
                {
                    "times": [r[0] - t0 for r in sel],
                    "outage": [r[5] for r in sel],
                    "label": f"topology {seg['topology'] + 1} ({seg['n_sbs']} SBSs)",
                    "oracle": seg.get("oracle_outage"),
                }
            )
        plots.plot_outage_vs_time(
            series, run_dir / "outage_time.png", title="max outage along the trajectory after each topology change"
        )
        (run_dir / "summary.json").write_text(json.dumps(summary, indent=1, allow_nan=False))
    return summary


def _fly_algorithm1(scenario, cfg, seed, changes, pos, run_dir, oracle, progress):
    process = TopologyProcess(scenario, np.random.default_rng(seed))
    train_dir = None if run_dir is None else Path(run_dir) / "algorithm1"
    if train_dir is not None:
        checkpoint.clear(train_dir)  # a flight always trains afresh; an old log must not mix in
    trainer = PaperTrainer(scenario, cfg, seed=seed, run_dir=train_dir, progress=progress)
    rows, segments, t = [], [], 0.0
    dt = scenario.dt
    for k in range(changes):
        sbs, slots = process.active_positions, process.slots
        t_change = process.next_change_s
        trainer.set_topology(sbs, pos)
        trainer.train()
        flight = trainer.greedy().flight
        rel, path = flight.sampled(dt)
        keep = t + rel < t_change
        times, positions = list(t + rel[keep]), list(path[keep])
        # Hover at the last point reached until the change.
        while times[-1] + dt < t_change:
            times.append(times[-1] + dt)
            positions.append(positions[-1])
        positions = np.array(positions)
        est = outage_many(
            scenario,
            positions,
            sbs,
            samples=cfg.outage_samples,
            seed=trainer.outage_seed,
            geometry=cfg.geometry,
            antennas=slots,
            **trainer.env.outage_options,
        )
        seg = {
            "topology": k,
            "n_sbs": len(sbs),
            "sbs": sbs.tolist(),
            "t_start_s": t,
            "t_end_s": t_change,
            "trajectory_time_s": flight.duration_s,
            "interrupted": bool(not keep.all()),
            "hover_point": positions[-1].tolist(),
            "hover_outage": float(est.max[-1]),
            "oracle_outage": _oracle(scenario, sbs, pos, seed + k, cfg.geometry) if oracle else None,
        }
        segments.append(seg)
        for tt, p, m, links in zip(times, positions, est.max, est.per_link):
            by_slot = [""] * scenario.m_u
            for slot, value in zip(slots, links):
                by_slot[int(slot)] = float(value)
            rows.append([float(tt), k, *map(float, p), float(m), *by_slot])
        pos, t = positions[-1].copy(), t_change
        process.advance_to(t_change)
    return rows, segments


def _fly_full_policy(scenario, cfg, seed, changes, pos, policy_dir, oracle):
    import torch
    from stable_baselines3 import TD3

    from ..envs import UavThzEnv

    env = UavThzEnv(
        scenario=scenario,
        horizon_changes=changes,
        start=pos,
        outage_samples=cfg.outage_samples,
        geometry=cfg.geometry,
        outage_method=cfg.outage_method,
    )
    if not (Path(policy_dir) / checkpoint.MODEL).exists():
        raise ValueError(f"--policy: no {checkpoint.MODEL} in {policy_dir}")
    torch.set_num_threads(cfg.torch_threads)
    model = TD3.load(Path(policy_dir) / checkpoint.MODEL, device=cfg.device)
    obs, info = env.reset(seed=seed)

    def row(info, topo):
        by_slot = [float(v) if on else "" for v, on in zip(info["per_link_outage"], info["active_mask"])]
        return [float(info.get("time_s", 0.0)), topo, *map(float, info["position"]), float(info["outage"]), *by_slot]

    rows = [row(info, 0)]
    topo, seg_start = 0, 0.0
    segments = []

    def close_segment(end_t, info_at_end, sbs, start_pos):
        segments.append(
            {
                "topology": topo,
                "n_sbs": int(len(sbs)),
                "sbs": sbs.tolist(),
                "t_start_s": seg_start,
                "t_end_s": end_t,
                "trajectory_time_s": None,
                "interrupted": False,
                "hover_point": [float(v) for v in info_at_end["position"]],
                "hover_outage": float(info_at_end["outage"]),
                "oracle_outage": _oracle(scenario, sbs, start_pos, seed + topo, cfg.geometry) if oracle else None,
            }
        )

    sbs_now = info["sbs_positions"][info["active_mask"]]
    start_pos, last_info = info["position"], info
    while True:
        action, _ = model.predict(obs, deterministic=True)
        obs, _, _, truncated, info = env.step(action)
        if info.get("changed"):
            close_segment(float(info["time_s"]), last_info, sbs_now, start_pos)
            topo += 1
            seg_start = float(info["time_s"])
            sbs_now = info["sbs_positions"][info["active_mask"]]
            start_pos = info["position"]
        if truncated:
            break
        rows.append(row(info, topo))
        last_info = info
    return rows, segments
