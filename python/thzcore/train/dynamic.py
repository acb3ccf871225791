"""The dynamic network (``thz fly``): several topology changes in a row, flown by
Algorithm 1 (default) or by a trained pilot (``--policy``), on the same topology sequence
for the same seed (:func:`thzcore.mission.fly_mission`).

Algorithm 1: at each change, train on the new topology from the UAV's current position
with the networks carried over, fly the greedy trajectory under the kinematic limits,
hover at its end until the next change. Training is treated as instantaneous (it is
computation, not flight time). A flight that a change interrupts ends where the UAV is
at that moment, and the next one starts there from rest.

A pilot (``thzcore.pilot``: the shipped ``default``, a run directory of
``thz train --variant full`` or a pilot file) acts at every control step; this path
needs numpy only.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path
from typing import Any

import numpy as np

from .._extras import MissingExtra
from ..channel import Geometry
from ..evaluation import start_point
from ..mission import Controller, MissionFlight, PilotController, UavState, fly_mission
from ..optimum import optimum
from ..scenario import Scenario
from ..tracker import Flight
from .config import TD3Config


def _oracle(scenario: Scenario, sbs: np.ndarray, start: np.ndarray, seed: int, geometry: Geometry) -> float:
    return optimum(scenario, sbs, start=start, seed=seed, geometry=geometry).max


class Algorithm1Controller:
    """Algorithm 1 as a :class:`thzcore.mission.Controller`: retrain at every change
    (instantaneously), then fly the greedy trajectory from rest and hover at its end."""

    name = "Algorithm 1"

    def __init__(self, scenario: Scenario, cfg: TD3Config, seed: int, run_dir: Path | None, progress: bool):
        from . import checkpoint
        from .algorithm1 import PaperTrainer

        train_dir = None if run_dir is None else Path(run_dir) / "algorithm1"
        if train_dir is not None:
            checkpoint.clear(train_dir)  # a flight always trains afresh; an old log must not mix in
        self.trainer = PaperTrainer(scenario, cfg, seed=seed, run_dir=train_dir, progress=progress)
        self.scenario = scenario
        self._flight: Flight | None = None
        self._since = 0.0
        self.trajectory_times: list[float] = []

    def on_change(self, state: UavState) -> None:
        self.trainer.set_topology(state.sbs, state.position)
        self.trainer.train()
        self._flight = self.trainer.greedy().flight
        self.trajectory_times.append(self._flight.duration_s)
        self._since = 0.0

    def step(self, state: UavState) -> tuple[np.ndarray, np.ndarray]:
        assert self._flight is not None, "on_change must come first"
        self._since += self.scenario.dt
        f = self._flight
        k = min(int(np.searchsorted(f.times, self._since - 1e-9)), len(f.times) - 1)
        return f.positions[k].copy(), f.velocities[k].copy()


def fly_dynamic(
    scenario: Scenario,
    cfg: TD3Config,
    seed: int,
    changes: int,
    run_dir: Path | None,
    start: np.ndarray | None = None,
    policy: str | None = None,
    oracle: bool = True,
    progress: bool = True,
    refine: bool = False,
) -> dict[str, Any]:
    """Flies the dynamic network for ``changes`` topologies from ``start`` (default the
    area centre at mid altitude) and writes ``flight.csv``, ``summary.json`` and the
    figure into ``run_dir``. ``policy``: None for Algorithm 1, else a pilot source of
    :func:`thzcore.pilot.load`; ``refine`` adds the hover refinement to a pilot."""
    if not 1 <= changes <= 1000:
        raise ValueError(f"changes = {changes} is out of range: allowed [1, 1000]")
    pos = start_point(scenario) if start is None else np.asarray(start, dtype=float)
    if policy is not None:
        from ..pilot import load

        controller: Controller = PilotController(load(policy), refine_hover=refine)
    else:
        if refine:
            raise ValueError("--refine applies to a pilot (--policy) only")
        controller = Algorithm1Controller(scenario, cfg, seed, run_dir, progress)
    flight = fly_mission(controller, scenario, seed, changes, start=pos, geometry=cfg.geometry)
    segments = []
    for seg in flight.segments:
        sbs = np.array(seg["sbs"])
        k = seg["topology"]
        segments.append(
            {
                "topology": k,
                "n_sbs": len(sbs),
                "sbs": seg["sbs"],
                "t_start_s": seg["t_start_s"],
                "t_end_s": seg["t_end_s"],
                "trajectory_time_s": (
                    controller.trajectory_times[k] if isinstance(controller, Algorithm1Controller) else None
                ),
                "hover_point": seg["end_point"],
                "hover_outage": seg["end_outage"],
                "mean_outage": seg["mean_outage"],
                "oracle_outage": (
                    _oracle(scenario, sbs, flight.positions[flight.topology == k][0], seed + k, cfg.geometry)
                    if oracle
                    else None
                ),
            }
        )
    summary = {
        "seed": seed,
        "changes": changes,
        "policy": "algorithm1" if policy is None else str(policy),
        "refine": refine,
        "mean_outage": flight.mean_outage,
        "segments": segments,
    }
    if run_dir is not None:
        _write(Path(run_dir), scenario, flight, summary)
    return summary


def _write(run_dir: Path, scenario: Scenario, flight: MissionFlight, summary: dict[str, Any]) -> None:
    run_dir.mkdir(parents=True, exist_ok=True)
    with open(run_dir / "flight.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        # Per-link outage by UAV antenna slot; a slot without an SBS is left empty.
        w.writerow(
            ["t_s", "topology", "x", "y", "z", "max_outage", *[f"outage_antenna{j}" for j in range(scenario.m_u)]]
        )
        for t, k, p, m, links in zip(
            flight.times, flight.topology, flight.positions, flight.outage, flight.per_link, strict=True
        ):
            by_slot = ["" if np.isnan(v) else float(v) for v in links]
            w.writerow([float(t), int(k), *map(float, p), float(m), *by_slot])
    (run_dir / "summary.json").write_text(json.dumps(summary, indent=1, allow_nan=False))
    try:
        from .. import plots
    except ImportError:  # pragma: no cover - plots needs only numpy to import
        return
    series = []
    for seg in summary["segments"]:
        sel = flight.topology == seg["topology"]
        series.append(
            {
                "times": (flight.times[sel] - seg["t_start_s"]).tolist(),
                "outage": flight.outage[sel].tolist(),
                "label": f"topology {seg['topology'] + 1} ({seg['n_sbs']} SBSs)",
                "oracle": seg.get("oracle_outage"),
            }
        )
    try:
        plots.plot_outage_vs_time(
            series, run_dir / "outage_time.png", title="max outage along the trajectory after each topology change"
        )
    except MissingExtra:  # the base install has no matplotlib: the data files are enough
        pass
