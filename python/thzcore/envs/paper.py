"""The paper variant: one fixed topology, position-only state, bounded displacements."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from gymnasium import spaces

from .. import kinematics
from .._checks import check_flight_point, check_int
from ..channel import DEFAULT_GEOMETRY, Geometry
from ..outage import REWARD_METHOD, REWARD_SAMPLES, Method, OutageResult, reward_of
from ..scenario import Scenario
from ..topology import TopologyProcess
from ._common import (
    SlotLayout,
    UavThzBase,
    check_action,
    check_sbs,
    check_seed,
)


class UavThzPaperEnv(UavThzBase):
    """The paper's setting for Algorithm 1 (registered as ``thzcore/UavThzPaper-v0``).

    One topology is fixed for the life of the env (until :meth:`set_topology`); every
    episode flies ``episode_steps`` steps from the same start point (until
    :meth:`set_start`), which in Algorithm 1 is the UAV's position when the topology
    changed.

    Observation
        ``Box(-1, 1, (3,), float32)``: the UAV position, x and y as ``2 x / W - 1``,
        z as ``2 (z - h_min) / (h_max - h_min) - 1``.
    Action
        ``Box(-1, 1, (3,), float32)``: a displacement ``d = a * max_step / max(1, |a|)``
        with ``max_step = v_max dt + a_max dt^2 / 2`` (m), so ``|d| <= max_step``: linear
        inside the unit ball, radially scaled to the sphere outside it. Components
        outside [-1, 1] raise ValueError (no silent clipping).
        Boundaries: a move leaving ``[h_min, h_max]`` keeps the old altitude (docs/model.md#motion);
        a move leaving ``[0, W]`` in x or y is clamped to the edge along that axis.
    Reward
        ``-ln(max(P_out, 1e-6))`` with ``P_out = max_i P_out,i`` from the core at the new
        position (docs/model.md#outage-and-reward), in [0, 13.82]. By default the outage comes from the
        deterministic quadrature (no estimation noise at all). With
        ``outage_method="mc"``, common random numbers: every step of an episode uses the
        same outage seed (``outage_seed`` if given, else one drawn from the env's
        ``np_random`` at reset), so reward differences between positions are not Monte
        Carlo noise.
    Starting state
        The start point (``start``, default the centre of the area at mid altitude);
        the reset seed only affects the outage seed.
    Episode end
        ``truncated`` after ``episode_steps`` steps (default 10, the paper's). There is
        no terminal state (``terminated`` is always False): the task is to reach and
        hold the best hover point, and nothing ends the flight early.
    Arguments
        scenario: ``thzcore.Scenario`` (default ``Scenario()``).
        sbs: (M, 2) SBS positions, m, 1 <= M <= m_u, in the area; default: drawn from
            ``topology_seed`` as docs/model.md#network-dynamics draws an initial topology.
        topology_seed: int >= 0 (default 0), used when ``sbs`` is None.
        start: (3,) start point in ``[0, W]^2 x [h_min, h_max]`` m.
        episode_steps: steps per episode, [1, 1e6] (default 10).
        outage_samples: Monte Carlo draws per outage estimate with ``outage_method="mc"``,
            [1, 2^36] (default 4096).
        outage_seed: None (a fresh seed per episode from ``np_random``) or a fixed int
            in [0, 2^63 - 1] used in every episode.
        geometry: ``"exact3d"`` (default) or ``"paper"`` (docs/model.md#geometry).
        outage_method: passed to ``thzcore.outage(method=...)``; one of
            ``thzcore.outage`` module's ``METHODS`` (default ``"quadrature"``).
        render_mode: None or ``"rgb_array"``; render_size: (width, height) px in [64, 4096].

    ``info`` (reset and step): ``outage`` (max), ``outage_stderr`` (of the worst link),
    ``worst_slot``, ``qos``, per-antenna arrays of length m_u ``per_link_outage``,
    ``per_link_stderr``, ``sbs_positions`` (m) and ``active_mask`` (entries of inactive
    antennas are 0), ``n_sbs``, ``outage_seed``, ``position`` (m), ``step``,
    ``max_step_m``, ``stopped`` (axes a boundary stopped, step only).
    """

    def __init__(
        self,
        scenario: Scenario | None = None,
        sbs: Any = None,
        topology_seed: int = 0,
        start: Any = None,
        episode_steps: int = 10,
        outage_samples: int = REWARD_SAMPLES,
        outage_seed: int | None = None,
        geometry: Geometry = DEFAULT_GEOMETRY,
        outage_method: Method = REWARD_METHOD,
        render_mode: str | None = None,
        render_size: tuple[int, int] = (480, 480),
    ) -> None:
        self._init_common(scenario, outage_samples, geometry, outage_method, outage_seed, render_mode, render_size)
        sc = self.scenario
        self.episode_steps = check_int("episode_steps", episode_steps, 1, 10**6)
        self.topology_seed = check_seed("topology_seed", topology_seed)
        if self.topology_seed is None:
            raise TypeError("topology_seed must be an int, got None")
        if sbs is None:
            process = TopologyProcess(sc, np.random.default_rng(self.topology_seed))
            self.set_topology(process.active_positions)
        else:
            self.set_topology(sbs)
        if start is None:
            start = (sc.area_m / 2.0, sc.area_m / 2.0, (sc.h_min + sc.h_max) / 2.0)
        self.set_start(start)
        self.max_step_m = sc.max_step_m
        self.observation_space = spaces.Box(-1.0, 1.0, shape=(3,), dtype=np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(3,), dtype=np.float32)
        self._pos = self.start.copy()
        self._steps = 0

    # -- caller controls ----------------------------------------------------------------------

    def set_start(self, point: Any) -> None:
        """Moves the start point of the following episodes (m, inside the flight box)."""
        self.start = check_flight_point(self.scenario, "start", point)

    def set_topology(self, sbs: Any) -> None:
        """Replaces the SBS set (M, 2) for the following episodes; SBS i uses antenna i."""
        self.sbs = check_sbs(self.scenario, "sbs", sbs)
        self.slots = np.arange(len(self.sbs))
        self._layout = SlotLayout.of(self.scenario.m_u, self.slots, self.sbs)
        self._start_outage: tuple[tuple[int, bytes], OutageResult] | None = None

    # -- gymnasium API ----------------------------------------------------------------------

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        self._draw_outage_seed()
        self._pos = self.start.copy()
        self._steps = 0
        self._path = [self._pos.copy()]
        self._last = self._outage_at_start()
        return self._observation(), self._info()

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        a = check_action(action, (3,))
        # on plain floats: numpy's operations on (3,) arrays, the same IEEE operations
        # (np.linalg.norm of a vector is the square root of a.dot(a))
        scale = self.max_step_m / max(1.0, math.sqrt(a.dot(a)))
        ax, ay, az = a.tolist()
        pos, stopped = kinematics.displacement_step_xyz(
            self.scenario, kinematics.as_xyz(self._pos), (ax * scale, ay * scale, az * scale)
        )
        self._pos = np.array(pos)
        self._steps += 1
        self._path.append(self._pos.copy())
        self._last = self.evaluate(self._pos, self.sbs, self.slots)
        info = self._info()
        info["stopped"] = np.array(stopped)
        truncated = self._steps >= self.episode_steps
        return self._observation(), reward_of(info["outage"]), False, truncated, info

    def ends_after_next_step(self) -> bool:
        """Whether the next step ends the episode (it truncates: nothing terminates it).
        A step draws nothing from numpy's global generator and shares no state with a
        learner, which lets a learner run its update meanwhile (thzcore.train.lean_collect)."""
        return self._steps + 1 >= self.episode_steps

    # -- pieces -------------------------------------------------------------------------------

    def _outage_at_start(self) -> OutageResult:
        """The outage at the start point, computed once per start point, outage seed and
        topology: the core's result is a function of those and the env's fixed settings,
        and Algorithm 1 resets to the same start with the same seed every episode."""
        key = (self._outage_seed, self.start.tobytes())
        if self._start_outage is None or self._start_outage[0] != key:
            self._start_outage = (key, self.evaluate(self._pos, self.sbs, self.slots))
        return self._start_outage[1]

    @property
    def position(self) -> np.ndarray:
        """The UAV position now, m."""
        return self._pos.copy()

    def _observation(self) -> np.ndarray:
        # normalised_position, clipped to [-1, 1] and rounded to float32, on plain floats
        sc = self.scenario
        x, y, z = self._pos.tolist()
        w, h_min = sc.area_m, sc.h_min
        scaled = (2.0 * x / w - 1.0, 2.0 * y / w - 1.0, 2.0 * (z - h_min) / (sc.h_max - h_min) - 1.0)
        return np.array([min(max(v, -1.0), 1.0) for v in scaled], dtype=np.float32)

    def _info(self) -> dict[str, Any]:
        info = self._slot_info(self.last_result, self.slots, self.sbs, self._layout)
        info.update(position=self._pos.copy(), step=self._steps, max_step_m=self.max_step_m)
        return info

    def _current_sbs(self) -> np.ndarray:
        return self.sbs

    def _time_s(self) -> float:
        return self._steps * self.scenario.dt
