"""Judging a pilot on held-out topologies against the oracle (issue 9's hover targets).

* **Topologies**: the initial draw of docs/model.md#network-dynamics, ``TopologyProcess(scenario,
  numpy.random.default_rng(seed)).active_positions``, for seeds in
  ``HELD_OUT_SEEDS`` (50 seeds from 1000). Training draws its topologies from
  generators seeded at ``thzcore.train.full.TRAIN_SEED_BASE`` (>= 1e9) and beyond, so
  no held-out seed is ever a training seed.
* **Flight**: from the area centre at mid altitude, at rest, for ``FLIGHT_S`` seconds.
* **Hover**: the point where the flight ends; its outage is the deterministic
  quadrature at rtol 1e-3, like the oracle's (``thzcore.optimum(method="quadrature")``
  from the same start), so ``hover / oracle`` carries no Monte Carlo noise.
* **Settle time**: the first instant (on the tracker's 0.1 s sub-steps) after which
  the outage stays within 2 % of its final value, against the minimum-time bound
  (bang-coast-bang, ``thzcore.min_time_profile``) from the start to the pilot's own
  hover point.
* **Refinement** (reported separately): :func:`thzcore.refine.refine` from the pilot's
  first waypoint, the instant it sees the network; the tracker flies straight to the
  refined point (waypoint pilots only).

The oracle's results are cached in a JSON file (about 6 s per topology to compute).
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

import numpy as np

from . import tracker
from .channel import Geometry
from .optimum import min_time_profile, optimum
from .outage import outage_many
from .pilot import HOVER_RTOL, SETTLE_WITHIN, Pilot, fly
from .refine import first_waypoint, refine
from .scenario import Scenario
from .topology import TopologyProcess

HELD_OUT_FIRST_SEED = 1000
HELD_OUT_COUNT = 50
HELD_OUT_SEEDS = tuple(range(HELD_OUT_FIRST_SEED, HELD_OUT_FIRST_SEED + HELD_OUT_COUNT))
FLIGHT_S = 60.0
"""Seconds flown per held-out topology: the longest minimum-time flight in the box is
about 30 s, so the UAV has settled well before the end."""


def start_point(scenario: Scenario) -> np.ndarray:
    """The area centre at mid altitude."""
    w = scenario.area_m
    return np.array([w / 2, w / 2, 0.5 * (scenario.h_min + scenario.h_max)])


def topology(scenario: Scenario, seed: int) -> np.ndarray:
    """The initial topology of docs/model.md#network-dynamics, drawn from ``default_rng(seed)``: (M_s, 2) m."""
    return TopologyProcess(scenario, np.random.default_rng(seed)).active_positions


class OracleCache:
    """``thzcore.optimum`` (quadrature, from the start point) per topology seed, cached on
    disk as JSON (keyed by seed; the SBSs are stored and checked)."""

    def __init__(self, scenario: Scenario, path: str | Path | None, geometry: Geometry = "exact3d"):
        self.scenario = scenario
        self.geometry = geometry
        self.path = None if path is None else Path(path)
        self._data: dict[str, dict[str, Any]] = {}
        if self.path is not None and self.path.exists():
            self._data = json.loads(self.path.read_text())

    def get(self, seed: int, sbs: np.ndarray) -> dict[str, Any]:
        key = str(seed)
        hit = self._data.get(key)
        if (
            hit is not None
            and np.allclose(hit["sbs"], sbs, rtol=0, atol=1e-9)
            and hit["scenario"] == self.scenario.to_dict()
        ):
            return hit
        sc = self.scenario
        res = optimum(sc, sbs, start=start_point(sc), seed=0, geometry=self.geometry, method="quadrature")
        entry = {
            "sbs": np.asarray(sbs).tolist(),
            "scenario": sc.to_dict(),
            "point": res.point.tolist(),
            "max": res.max,
            "seconds": res.timing_s["total"],
            "baselines": {b.name: {"point": b.point.tolist(), "max": b.max} for b in res.baselines},
        }
        self._data[key] = entry
        if self.path is not None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            tmp = self.path.with_name("tmp-" + self.path.name)
            tmp.write_text(json.dumps(self._data, indent=1))
            tmp.replace(self.path)
        return entry


@dataclasses.dataclass(frozen=True)
class HoverJudgement:
    """One pilot on one held-out topology."""

    seed: int
    n_sbs: int
    hover_point: list[float]
    hover_outage: float
    oracle_outage: float
    ratio: float
    """hover / oracle."""
    settle_s: float
    bound_s: float
    """Minimum-time bound from the start to the pilot's own hover point."""
    refined_outage: float | None
    refined_ratio: float | None
    refine_evaluations: int | None
    refine_s: float | None
    refined_settle_s: float | None
    """With the refinement: the refinement runs from the pilot's first waypoint and the
    tracker flies straight to the refined point; settled as above."""
    refined_bound_s: float | None
    """Minimum-time bound from the start to the refined point."""
    decision_ms_median: float
    decision_ms_max: float
    """The flight's slowest decision: with a hover value, the one that scores the
    candidates (the first; later ones reuse it while the topology stays)."""
    baselines: dict[str, float]
    """Each baseline's outage over the oracle's."""

    @property
    def settle_ratio(self) -> float:
        return self.settle_s / self.bound_s if self.bound_s > 0 else 1.0

    @property
    def refined_settle_ratio(self) -> float | None:
        if self.refined_settle_s is None or self.refined_bound_s is None:
            return None
        return self.refined_settle_s / self.refined_bound_s if self.refined_bound_s > 0 else 1.0

    def to_dict(self) -> dict[str, Any]:
        return {
            **dataclasses.asdict(self),
            "settle_ratio": self.settle_ratio,
            "refined_settle_ratio": self.refined_settle_ratio,
        }


def judge(
    pilot: Pilot,
    scenario: Scenario,
    seeds: Any = HELD_OUT_SEEDS,
    oracle: OracleCache | None = None,
    with_refinement: bool = True,
    flight_s: float = FLIGHT_S,
) -> list[HoverJudgement]:
    """Flies ``pilot`` over each held-out topology and compares with the oracle."""
    oracle = oracle or OracleCache(scenario, None, pilot.geometry)
    out = []
    for seed in seeds:
        sbs = topology(scenario, int(seed))
        out.append(
            judge_topology(pilot, scenario, sbs, oracle.get(int(seed), sbs), int(seed), with_refinement, flight_s)
        )
    return out


def judge_topology(
    pilot: Pilot,
    scenario: Scenario,
    sbs: np.ndarray,
    oracle_entry: dict[str, Any],
    seed: int = -1,
    with_refinement: bool = True,
    flight_s: float = FLIGHT_S,
) -> HoverJudgement:
    """:func:`judge` on one topology ``sbs`` (M, 2), against ``oracle_entry`` (what
    :meth:`OracleCache.get` returns for it); ``seed`` only labels the result."""
    orc = oracle_entry
    start = start_point(scenario)
    flight = fly(pilot, scenario, sbs, start=start, duration_s=flight_s)
    fine = outage_along(scenario, flight.fine_positions, sbs, pilot.geometry)
    settle = _settle(flight.fine_times, fine)
    bound = min_time_profile(float(np.linalg.norm(flight.hover_point - start)), scenario.v_max, scenario.a_max)
    refined, refined_settle, refined_bound = None, None, None
    if with_refinement:
        # The refinement starts from the pilot's first waypoint, the instant the network
        # is seen, and the UAV flies straight to the refined point.
        first = first_waypoint(pilot, scenario, sbs, start)
        refined = refine(scenario, sbs, first, geometry=pilot.geometry)
        times, path = _fly_to(scenario, start, refined.point, flight_s)
        refined_settle = _settle(times, outage_along(scenario, path, sbs, pilot.geometry))
        dist = float(np.linalg.norm(refined.point - start))
        refined_bound = min_time_profile(dist, scenario.v_max, scenario.a_max).total_time_s
    return HoverJudgement(
        seed=int(seed),
        n_sbs=len(sbs),
        hover_point=flight.hover_point.tolist(),
        hover_outage=flight.hover_outage,
        oracle_outage=orc["max"],
        ratio=flight.hover_outage / orc["max"],
        settle_s=settle,
        bound_s=bound.total_time_s,
        refined_outage=None if refined is None else refined.outage,
        refined_ratio=None if refined is None else refined.outage / orc["max"],
        refine_evaluations=None if refined is None else refined.evaluations,
        refine_s=None if refined is None else refined.wall_s,
        refined_settle_s=refined_settle,
        refined_bound_s=refined_bound,
        decision_ms_median=float(np.median(flight.decision_s) * 1e3),
        decision_ms_max=float(np.max(flight.decision_s) * 1e3),
        baselines={k: v["max"] / orc["max"] for k, v in orc["baselines"].items()},
    )


def outage_along(scenario: Scenario, positions: np.ndarray, sbs: np.ndarray, geometry: Geometry) -> np.ndarray:
    """Network max-outage (quadrature at ``HOVER_RTOL``) at each of ``positions`` (K, 3).
    The quadrature of a position does not depend on the others, so each distinct position
    is computed once: a settled flight repeats its hover point for most of its sub-steps."""
    points = np.asarray(positions, dtype=np.float64)
    unique, inverse = np.unique(points, axis=0, return_inverse=True)
    values = outage_many(scenario, unique, sbs, geometry=geometry, method="quadrature", rtol=HOVER_RTOL).max
    return np.asarray(values, dtype=np.float64)[inverse.reshape(-1)]


def _fly_to(scenario: Scenario, start: np.ndarray, point: np.ndarray, flight_s: float) -> tuple[np.ndarray, np.ndarray]:
    """The tracker's flight from rest at ``start`` to ``point``, on its sub-steps."""
    t, pos = [0.0], [start.copy()]
    p, vel = start.copy(), np.zeros(3)
    for k in range(int(flight_s / scenario.dt)):
        step = tracker.track_step(scenario, p, vel, point)
        n = len(step.positions)
        t.extend(k * scenario.dt + scenario.dt * np.arange(1, n + 1) / n)
        pos.extend(step.positions)
        p, vel = step.position, step.velocity
    return np.array(t), np.array(pos)


def _settle(times: np.ndarray, values: np.ndarray) -> float:
    final = float(values[-1])
    outside = np.flatnonzero(np.abs(values - final) > SETTLE_WITHIN * final)
    if len(outside) == 0:
        return 0.0
    k = int(outside[-1]) + 1
    return float(times[min(k, len(times) - 1)])


def summary(rows: list[HoverJudgement]) -> dict[str, Any]:
    """Median and 90th percentile of the ratios, with and without refinement."""

    def q(values: list[float]) -> dict[str, float]:
        arr = np.asarray(values, dtype=float)
        return {"median": float(np.median(arr)), "p90": float(np.quantile(arr, 0.9)), "max": float(arr.max())}

    s = {
        "topologies": len(rows),
        "hover_over_oracle": q([r.ratio for r in rows]),
        "settle_over_bound": q([r.settle_ratio for r in rows]),
        "decision_ms": q([r.decision_ms_median for r in rows]),
        "decision_max_ms": q([r.decision_ms_max for r in rows]),
    }
    if rows and rows[0].refined_ratio is not None:
        s["refined_over_oracle"] = q([r.refined_ratio for r in rows if r.refined_ratio is not None])
        s["refined_settle_over_bound"] = q([r.refined_settle_ratio for r in rows if r.refined_settle_ratio is not None])
        s["refine_s"] = q([r.refine_s for r in rows if r.refine_s is not None])
    for name in rows[0].baselines if rows else []:
        s[f"{name}_over_oracle"] = q([r.baselines[name] for r in rows])
    return s
