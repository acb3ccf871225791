"""One complete Algorithm-1 run on one topology and what a researcher wants from
it: the learning curve, the greedy trajectory flown under the kinematic limits,
its hover point measured against the oracle optimum and the baselines, and the
figures. Shared by ``thz train`` and ``scripts/reproduce_paper.py``."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from .. import plots
from ..optimum import min_time_profile, optimum
from ..outage import outage_many
from ..scenario import Scenario
from .algorithm1 import PaperTrainer
from .config import TD3Config

MA_WINDOW = 40
"""Episodes of the moving average (the paper's Fig. 2)."""
CONVERGED_WITHIN = 0.05
"""The moving average has converged once it stays within 5% of its final value."""


def convergence_episode(rewards: npt.ArrayLike, window: int = MA_WINDOW, within: float = CONVERGED_WITHIN) -> int:
    """First episode (1-based) from which the ``window``-episode moving average stays
    within ``within`` (relative) of its final value."""
    ma = plots.moving_average(rewards, window)
    final = ma[-1]
    outside = np.flatnonzero(np.abs(ma - final) > within * abs(final))
    return int(outside[-1] + 2) if len(outside) else 1


def default_start(scenario: Scenario) -> np.ndarray:
    """The area centre at mid altitude (the paper env's default start)."""
    w = scenario.area_m
    return np.array([w / 2, w / 2, 0.5 * (scenario.h_min + scenario.h_max)])


def run_paper(
    scenario: Scenario | None,
    sbs: np.ndarray | None,
    cfg: TD3Config,
    seed: int,
    run_dir: Path | None,
    start: np.ndarray | None = None,
    resume: bool = False,
    oracle: bool = True,
    progress: bool = True,
    eval_samples: int | None = None,
    cfg_changes: dict[str, Any] | None = None,
    trust_run_dir: bool = False,
) -> dict[str, Any]:
    """Trains (or resumes), flies the greedy trajectory, evaluates and writes the figures.

    The hover point, the start, the oracle and the baselines are all evaluated with
    the same final draws (the oracle's final samples and seed), so their outages
    compare without Monte Carlo noise between them. On ``resume`` the saved run's
    scenario, topology and config are used, with ``cfg_changes`` applied.
    """
    if resume:
        if run_dir is None:
            raise ValueError("resume: give the run directory (--out)")
        trainer = PaperTrainer.resume(run_dir, progress=progress, trust_run_dir=trust_run_dir, **(cfg_changes or {}))
    else:
        if scenario is None or sbs is None:
            raise ValueError("a new run needs a scenario and the SBS positions")
        first = default_start(scenario) if start is None else np.asarray(start, dtype=float)
        trainer = PaperTrainer(scenario, cfg, seed=seed, run_dir=run_dir, progress=progress)
        trainer.set_topology(np.asarray(sbs, dtype=float), first)
    env = trainer.paper_env
    # a resumed run evaluates with its own seed, not the caller's
    scenario, cfg, sbs, start, seed = trainer.scenario, trainer.cfg, env.sbs, env.start, trainer.seed
    episodes = trainer.train()
    rewards = [e["reward"] for e in episodes]
    greedy = trainer.greedy()
    end = greedy.flight.end

    opt = optimum(scenario, sbs, start=start, seed=seed, geometry=cfg.geometry) if oracle else None
    n_eval = opt.samples if opt is not None else (eval_samples or 500_000)
    eval_seed = opt.seed if opt is not None else seed + 1
    # the hover point, the last waypoint and the start in one call: the same draws at every
    # position, so the same numbers as three outage() calls (tests/test_outage.py), with the
    # draws made once and the three positions' chunks in one parallel pass
    points = np.array([end, greedy.waypoints[-1], start], dtype=float)
    evaluated = outage_many(scenario, points, sbs, samples=n_eval, seed=eval_seed, geometry=cfg.geometry)
    hover_max, last_max, start_max = (float(v) for v in evaluated.max)
    bound = min_time_profile(float(np.linalg.norm(end - start)), scenario.v_max, scenario.a_max)

    times, positions = greedy.flight.sampled(scenario.dt)
    along = outage_many(
        scenario,
        positions,
        sbs,
        samples=cfg.outage_samples,
        seed=trainer.outage_seed,
        geometry=cfg.geometry,
        **env.outage_options,
    )
    result = {
        "seed": seed,
        "sbs": np.asarray(sbs).tolist(),
        "start": np.asarray(start).tolist(),
        "episodes": len(rewards),
        "episode_rewards": rewards,
        "convergence_episode": convergence_episode(rewards) if len(rewards) >= 2 else None,
        "greedy_waypoints": greedy.waypoints.tolist(),
        "hover_point": end.tolist(),
        "hover_rule": cfg.hover,
        "hover_waypoint": greedy.hover_index,
        "last_waypoint_outage": last_max,
        "hover": {
            "per_link": evaluated.per_link[0].tolist(),
            "stderr": evaluated.stderr[0].tolist(),
            "max": hover_max,
            "samples": evaluated.samples,
            "seed": evaluated.seed,
        },
        "start_outage": start_max,
        "trajectory_time_s": greedy.flight.duration_s,
        "min_time_bound_s": bound.total_time_s,
        "path_length_m": greedy.flight.path_length_m,
        "outage_along_flight": {"times": times.tolist(), "max": along.max.tolist()},
        "cfg": cfg.to_dict(),
        "scenario": scenario.to_dict(),
    }
    if opt is not None:
        result["oracle"] = {
            "point": opt.point.tolist(),
            "max": opt.max,
            "max_stderr": opt.max_stderr,
            "min_time_s": opt.flight.total_time_s,
            "hover_over_oracle": hover_max / opt.max if opt.max > 0 else None,
            "last_waypoint_over_oracle": last_max / opt.max if opt.max > 0 else None,
        }
        result["baselines"] = {
            b.name: {
                "point": b.point.tolist(),
                "max": b.max,
                "max_stderr": b.max_stderr,
                "over_oracle": b.max / opt.max if opt.max > 0 else None,
                "min_time_s": min_time_profile(
                    float(np.linalg.norm(b.point - start)), scenario.v_max, scenario.a_max
                ).total_time_s,
            }
            for b in opt.baselines
        }
    if run_dir is not None:
        run_dir = Path(run_dir)
        run_dir.mkdir(parents=True, exist_ok=True)
        plots.plot_rewards(
            rewards, run_dir / "rewards.png", window=MA_WINDOW, title="TD3 (Algorithm 1): episode reward"
        )
        plots.plot_trajectory_3d(
            scenario,
            sbs,
            greedy.flight.positions,
            run_dir / "trajectory.png",
            optimum=None if opt is None else opt.point,
            waypoints=greedy.waypoints,
            title=f"greedy trajectory, T_ep = {greedy.flight.duration_s:.1f} s",
        )
        plots.plot_outage_vs_time(
            [
                {
                    "times": times,
                    "outage": along.max,
                    "label": "along the greedy trajectory",
                    "oracle": None if opt is None else opt.max,
                }
            ],
            run_dir / "outage_time.png",
        )
        (run_dir / "result.json").write_text(json.dumps(result, indent=1, allow_nan=False))
    return result
