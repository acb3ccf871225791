"""The dynamic network flown by any pilot: one topology sequence per seed, the same for
every pilot, so their flights compare (the paper's Fig. 4 in the dynamic setting).

The topology process is the one of docs/model.md#network-dynamics (:class:`thzcore.topology.TopologyProcess`,
seeded with ``numpy.random.default_rng(seed)``); a change due at ``t`` takes effect at
the first control instant at or after ``t``, as in the full env. At every control
instant the UAV's network outage is evaluated with the deterministic quadrature.

A controller decides the motion. Shipped here, all pure numpy:

* :class:`PilotController`: a trained pilot (:mod:`thzcore.pilot`) acting at every step,
  optionally with a local refinement (:mod:`thzcore.refine`) of its first waypoint after
  each change;
* :class:`PointController`: flies the tracker to a point chosen at each change, the
  instant the change happens. With :func:`oracle_point` it is the *oracle pilot* (the
  minimum-time flight to each new topology's optimum, ``thzcore.optimum``); with
  :func:`centroid_point` one of the two baselines.

Algorithm 1 (retraining at every change) is a controller of ``thzcore.train.dynamic``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any, Protocol

import numpy as np

from . import tracker
from .actuation import actuate
from .channel import Geometry
from .observation import full_observation
from .outage import REWARD_METHOD, REWARD_QUADRATURE_RTOL, outage, outage_many
from .pilot import HOVER_RTOL, Pilot
from .refine import refine
from .scenario import Scenario
from .topology import TopologyProcess


@dataclasses.dataclass
class UavState:
    """Where the UAV is, and what it knows about the network, at one control instant."""

    time_s: float
    position: np.ndarray
    velocity: np.ndarray
    slot_positions: np.ndarray
    """(m_u, 2) SBS positions by antenna slot, m (0 where the slot is free)."""
    active: np.ndarray
    """(m_u,) bool."""
    per_link: np.ndarray
    """Outage of each active slot at ``position`` (the env's estimator)."""

    @property
    def sbs(self) -> np.ndarray:
        return np.asarray(self.slot_positions[self.active], dtype=np.float64)

    @property
    def slots(self) -> np.ndarray:
        return np.flatnonzero(self.active)


class Controller(Protocol):
    """Decides the UAV's motion in the dynamic network."""

    name: str

    def on_change(self, state: UavState) -> None:
        """A new topology took effect at ``state.time_s`` (also called at the start)."""

    def step(self, state: UavState) -> tuple[np.ndarray, np.ndarray]:
        """Position and velocity after one control step from ``state``."""


class PilotController:
    """A trained pilot acting at every control step.

    With ``refine_hover`` (waypoint pilots) the pilot's first waypoint after each change
    is refined at once with the deterministic outage (:mod:`thzcore.refine`) and the
    tracker flies to the refined point until the next change; its computing time, like
    the oracle pilot's, is not flight time (``refinements`` records it).

    The pilot's waypoint is part of its state, as in the env: it starts at the start
    point and carries over a topology change."""

    def __init__(self, pilot: Pilot, refine_hover: bool = False, name: str | None = None):
        if refine_hover and pilot.action_mode != "waypoint":
            raise ValueError(f"refine_hover needs a waypoint pilot, this one acts with {pilot.action_mode!r}")
        self.pilot = pilot
        pilot.forget()  # a flight does not depend on what the pilot decided before it
        self.refine_hover = refine_hover
        self.name = name or ("pilot + refinement" if refine_hover else "pilot")
        self._target: np.ndarray | None = None
        self._hold: np.ndarray | None = None
        self.refinements: list[dict[str, Any]] = []

    def on_change(self, state: UavState) -> None:
        self._hold = None
        if self._target is None:
            self._target = state.position.copy()

    def step(self, state: UavState) -> tuple[np.ndarray, np.ndarray]:
        sc = self.pilot.scenario
        if self._hold is not None:
            held = tracker.track_step(sc, state.position, state.velocity, self._hold)
            return held.position, held.velocity
        assert self._target is not None, "on_change must come first"
        obs = full_observation(
            sc,
            state.position,
            state.velocity,
            state.slot_positions,
            state.active,
            state.per_link,
            self._target if self.pilot.with_target else None,
        )
        # the refinement starts from the decision's end, so it runs to its end at once
        action = np.clip(self.pilot.act(obs, anytime=not self.refine_hover).astype(np.float64), -1.0, 1.0)
        move = actuate(sc, self.pilot.action_mode, state.position, state.velocity, action)
        self._target = move.target if move.target is not None else move.position
        if self.refine_hover:
            r = refine(sc, state.sbs, self._target, geometry=self.pilot.geometry)
            self.refinements.append({"time_s": state.time_s, "evaluations": r.evaluations, "wall_s": r.wall_s})
            self._hold = r.point
            self._target = r.point.copy()
            held = tracker.track_step(sc, state.position, state.velocity, self._hold)
            return held.position, held.velocity
        return move.position, move.velocity


class PointController:
    """Flies the tracker toward ``choose(state)``, chosen the instant each topology takes
    effect (the decision's computing time is not flight time)."""

    def __init__(self, name: str, choose: Callable[[UavState], np.ndarray], scenario: Scenario):
        self.name = name
        self.choose = choose
        self.scenario = scenario
        self._target: np.ndarray | None = None
        self.targets: list[np.ndarray] = []

    def on_change(self, state: UavState) -> None:
        self._target = np.asarray(self.choose(state), dtype=np.float64)
        self.targets.append(self._target.copy())

    def step(self, state: UavState) -> tuple[np.ndarray, np.ndarray]:
        assert self._target is not None, "on_change must come first"
        move = tracker.track_step(self.scenario, state.position, state.velocity, self._target)
        return move.position, move.velocity


def oracle_point(scenario: Scenario, geometry: Geometry = "exact3d", seed: int = 0) -> Callable[[UavState], np.ndarray]:
    """The oracle's hover point of the state's topology (``thzcore.optimum``, quadrature)."""
    from .optimum import optimum

    def choose(state: UavState) -> np.ndarray:
        return optimum(
            scenario, state.sbs, start=state.position, seed=seed, geometry=geometry, method="quadrature"
        ).point

    return choose


def refined_point(scenario: Scenario, geometry: Geometry = "exact3d") -> Callable[[UavState], np.ndarray]:
    """The refinement alone, without a pilot: :func:`thzcore.refine.refine` from where the
    UAV is when the topology changes (the baseline that says what the pilot adds to it)."""

    def choose(state: UavState) -> np.ndarray:
        return refine(scenario, state.sbs, state.position, geometry=geometry).point

    return choose


def centroid_point(
    scenario: Scenario, altitude: float | None = None, geometry: Geometry = "exact3d"
) -> Callable[[UavState], np.ndarray]:
    """Above the SBS centroid: at ``altitude`` m, or (None) at its best altitude among 101
    over ``[h_min, h_max]`` under the quadrature (the oracle's ``centroid_best_z``)."""

    def choose(state: UavState) -> np.ndarray:
        c = state.sbs.mean(axis=0)
        if altitude is not None:
            return np.array([c[0], c[1], float(altitude)])
        zs = np.linspace(scenario.h_min, scenario.h_max, 101)
        pts = np.column_stack([np.full_like(zs, c[0]), np.full_like(zs, c[1]), zs])
        vals = outage_many(scenario, pts, state.sbs, geometry=geometry, method="quadrature").max
        return np.asarray(pts[int(np.argmin(vals))], dtype=np.float64)

    return choose


@dataclasses.dataclass(frozen=True)
class MissionFlight:
    """One controller's flight through the dynamic network."""

    name: str
    seed: int
    times: np.ndarray
    """(K,) control instants, s."""
    positions: np.ndarray
    """(K, 3) m."""
    outage: np.ndarray
    """(K,) network outage at each instant (quadrature, rtol 1e-3)."""
    per_link: np.ndarray
    """(K, m_u) outage of each antenna slot at each instant (NaN where the slot is free)."""
    topology: np.ndarray
    """(K,) index of the topology in force."""
    segments: list[dict[str, Any]]
    """Per topology: SBSs, start and end time, outage at the end."""

    @property
    def mean_outage(self) -> float:
        """Time-averaged network max-outage over the flight."""
        return float(np.mean(self.outage))


def _per_link(scenario: Scenario, position: np.ndarray, process: TopologyProcess, geometry: Geometry) -> np.ndarray:
    return outage(
        scenario,
        position,
        process.active_positions,
        geometry=geometry,
        antennas=process.slots,
        method=REWARD_METHOD,
        rtol=REWARD_QUADRATURE_RTOL,
    ).per_link


def fly_mission(
    controller: Controller,
    scenario: Scenario,
    seed: int,
    changes: int,
    start: Any = None,
    geometry: Geometry = "exact3d",
) -> MissionFlight:
    """Flies ``controller`` from ``start`` (default the area centre at mid altitude, at
    rest) through ``changes`` topologies of the seeded process; the flight ends when the
    ``changes``-th change takes effect."""
    if not 1 <= int(changes) <= 1000:
        raise ValueError(f"changes = {changes} is out of range: allowed [1, 1000]")
    sc = scenario
    w = sc.area_m
    pos = (
        np.array([w / 2, w / 2, 0.5 * (sc.h_min + sc.h_max)]) if start is None else np.asarray(start, dtype=np.float64)
    )
    vel = np.zeros(3)
    process = TopologyProcess(sc, np.random.default_rng(seed))
    t, k, topo = 0.0, 0, 0
    times, positions, topologies = [], [], []
    segments = [
        {"topology": 0, "t_start_s": 0.0, "sbs": process.active_positions.tolist(), "slots": process.slots.tolist()}
    ]

    def state() -> UavState:
        per_link = _per_link(sc, pos, process, geometry)
        return UavState(t, pos.copy(), vel.copy(), process.positions.copy(), process.active.copy(), per_link)

    controller.on_change(state())
    while True:
        times.append(t)
        positions.append(pos.copy())
        topologies.append(topo)
        pos, vel = controller.step(state())
        k += 1
        t = k * sc.dt
        if process.advance_to(t):
            segments[-1]["t_end_s"] = t
            topo += 1
            if topo >= changes:
                break
            segments.append(
                {
                    "topology": topo,
                    "t_start_s": t,
                    "sbs": process.active_positions.tolist(),
                    "slots": process.slots.tolist(),
                }
            )
            controller.on_change(state())
    # Judge every instant with one parallel call per topology, at the hover tolerance.
    positions_arr = np.array(positions)
    topo_arr = np.array(topologies)
    out = np.empty(len(times))
    by_slot = np.full((len(times), sc.m_u), np.nan)
    for seg in segments:
        sel = topo_arr == seg["topology"]
        res = outage_many(
            sc,
            positions_arr[sel],
            np.array(seg["sbs"]),
            geometry=geometry,
            antennas=seg["slots"],
            method="quadrature",
            rtol=HOVER_RTOL,
        )
        out[sel] = res.max
        rows = np.flatnonzero(sel)
        by_slot[np.ix_(rows, seg["slots"])] = res.per_link
        seg["end_outage"] = float(res.max[-1])
        seg["end_point"] = positions_arr[sel][-1].tolist()
        seg["mean_outage"] = float(np.mean(res.max))
    return MissionFlight(controller.name, int(seed), np.array(times), positions_arr, out, by_slot, topo_arr, segments)
