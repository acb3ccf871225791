"""The full variant: point-mass UAV, changing topology, a learner that generalises."""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
from gymnasium import spaces

from .._checks import check_choice, check_flight_point, check_int
from ..actuation import ACTION_MODES, actuate
from ..allocate import Allocation, allocate
from ..batched_motion import core_moves, move_many
from ..channel import DEFAULT_GEOMETRY, Geometry
from ..observation import observation_size
from ..outage import REWARD_METHOD, REWARD_QUADRATURE_RTOL, REWARD_SAMPLES, Method, OutageResult, reward_of
from ..scenario import Scenario
from ..topology import TopologyProcess
from ._common import (
    SlotLayout,
    UavThzBase,
    check_action,
    check_sbs,
)
from .outcomes import Outcomes, State, evaluate_states, outcomes_of_results

Job = tuple[np.ndarray, np.ndarray, np.ndarray]
"""One outage evaluation for the core: uav (3,), sbs (M, 2), antennas (M,)."""
StepDetails = tuple[np.ndarray, np.ndarray, float, np.ndarray, np.ndarray]
"""What a step's ``info`` reports of the motion: stopped, acceleration, max_accel, braked, path."""

ALLOCATE_CHOICES = {"power": (True, False), "size": (False, True), "power,size": (True, True)}
"""The ``allocate=`` values: which levers :func:`thzcore.allocate` moves at every step."""
DEFAULT_ALLOCATE_WINDOW = 2
"""Sizes searched around the last step's, per link, when ``allocate`` includes the size."""


@dataclasses.dataclass(frozen=True)
class AllocatedOutage(OutageResult):
    """The outage after the allocation, with the allocation (so it travels with the result)."""

    allocation: Allocation | None = None


def check_allocate(value: Any) -> tuple[bool, bool] | None:
    """``None``, ``"power"``, ``"size"`` or ``"power,size"`` (also as a sequence of names)."""
    if value is None:
        return None
    if isinstance(value, (list, tuple)):
        value = ",".join(sorted(str(v) for v in value))
    if not isinstance(value, str):
        raise TypeError(f"allocate must be None or a string such as 'power,size', got {value!r}")
    key = ",".join(sorted(t.strip() for t in value.split(",") if t.strip()))
    if key not in ALLOCATE_CHOICES:
        allowed = ", ".join(repr(k) for k in (None, *ALLOCATE_CHOICES))
        raise ValueError(f"allocate = {value!r} is out of range: allowed one of {allowed}")
    return ALLOCATE_CHOICES[key]


class UavThzEnv(UavThzBase):
    """UAV serving a changing set of THz small cells (registered as ``thzcore/UavThz-v0``).

    State: UAV position and velocity (docs/model.md#motion) and the active SBSs, which
    change every ``T ~ U[t_min, t_max]`` s as in docs/model.md#network-dynamics (SBSs sit in ``m_u``
    antenna slots; see :mod:`thzcore.topology`).

    Observation
        ``Box(-1, 1, (6 + 4 m_u,), float32)`` (30 for m_u = 6; 9 + 4 m_u with the waypoint action):

        * ``[0:3]`` UAV position: ``2 x / W - 1``, ``2 y / W - 1``, ``2 (z - h_min) / (h_max - h_min) - 1``;
        * ``[3:6]`` velocity ``v / v_max`` (``|v| <= v_max`` so each component is in [-1, 1]);
        * with ``action="waypoint"`` only (observation of 33 floats): ``[6:9]`` the commanded
          waypoint, normalised like the position (the start point at a reset);
        * then for each antenna slot ``j = 0..m_u-1`` four numbers: the SBS position relative
          to the UAV on the ground, ``(x_j - x_u) / W`` and ``(y_j - y_u) / W`` (the vertical
          offset is ``-z_u`` for every SBS and already in the position), the mask (1 active,
          0 absent) and the link's outage at the current position ``1 + log10(max(P_out,j, 1e-6)) / 3``
          (1 = certain outage, -1 = at most 1e-6). Absent slots hold ``(0, 0, 0, -1)``.
    Action
        ``Box(-1, 1, (3,), float32)``, read according to ``action`` (:mod:`thzcore.actuation`):

        * ``"acceleration"`` (default): commanded acceleration ``a_max * a / max(1, |a|)``
          m/s^2 (the cube mapped into the ball of radius a_max: linear inside the unit
          ball, radially scaled outside);
        * ``"velocity"``: commanded velocity ``v_max * a / max(1, |a|)`` m/s, reached with
          at most ``a_max``;
        * ``"waypoint"``: a target point of the flight box in the position's normalised
          coordinates; the path tracker flies toward it for the step (10 sub-steps of the
          same point-mass model) and brakes to rest at it.

        Components outside [-1, 1] raise ValueError.
        Motion (:func:`thzcore.kinematics.accel_step`, every step or sub-step): the command is
        projected onto the accelerations after which the UAV can still brake to rest before
        every face of ``[0, W]^2 x [h_min, h_max]`` (at ``a_max / sqrt(3)`` per axis, so braking
        in a corner stays within ``a_max``; the command itself wherever that holds, i.e. away
        from the faces), then ``|v| <= v_max`` by projecting the new velocity onto the speed ball
        with a consistent displacement. So ``|a| <= a_max`` and ``|v| <= v_max`` on every step,
        no move leaves the box, and full thrust toward a face brings the UAV to rest at it (the
        altitude rule and the edge stop of docs/model.md#motion never act).
    Reward
        ``-ln(max(P_out, 1e-6))``, ``P_out = max_i P_out,i`` from the core at the new
        position under the topology in force at the new time (a change that falls in the
        step counts), in [0, 13.82]. The outage is the deterministic quadrature by
        default; with ``outage_method="mc"``, common random numbers: one outage seed
        per episode (``outage_seed`` if given, else drawn from ``np_random`` at reset).
        With ``allocate``, ``P_out`` is the max outage after :func:`thzcore.allocate` at the
        new position (the joint problem: the agent flies, the allocation follows), warm
        started from the last step's allocation while the antenna slots stay the same:
        powers balanced to the certified optimum, sizes searched within
        ``allocate_window`` places of the last step's (the first step of an episode and
        every change of slots search all sizes).
    Starting state
        Time 0, velocity 0, position ``start`` if given, else uniform in
        ``[0, W]^2 x [h_min, h_max]``; initial topology as in docs/model.md#network-dynamics (M_s uniform in
        ``{m_s_min..m_u}``, SBSs uniform in the area, in slots ``0..M_s-1``).
    Episode end
        ``truncated`` at the step where the ``horizon_changes``-th topology change takes
        effect (default 3, i.e. about 3 x 27.5 s); the last observation already shows the
        new topology. ``terminated`` is always False: nothing in the model ends a mission
        (the UAV cannot crash, the boundaries only stop it).
    Arguments
        scenario: ``thzcore.Scenario`` (default ``Scenario()``).
        horizon_changes: topology changes per episode, [1, 1e6] (default 3).
        start: None or a fixed (3,) start point in ``[0, W]^2 x [h_min, h_max]`` m.
        outage_samples: Monte Carlo draws per outage estimate with ``outage_method="mc"``,
            [1, 2^36] (default 4096).
        outage_seed: None (fresh per episode) or a fixed int in [0, 2^63 - 1] for every episode.
        geometry: ``"exact3d"`` (default) or ``"paper"``.
        outage_method: passed to ``thzcore.outage(method=...)`` (default ``"quadrature"``).
        action: ``"acceleration"`` (default), ``"velocity"`` or ``"waypoint"``.
        sbs: None (the changing topology of docs/model.md#network-dynamics) or a fixed (M, 2) topology in slots
            ``0..M-1`` that never changes (Algorithm 1 with the full observation); then
            ``horizon_steps`` is required.
        horizon_steps: None, or truncate after this many steps, [1, 1e6] (whichever of
            this and ``horizon_changes`` comes first).
        allocate: None (default: the scenario's powers and sizes), ``"power"``, ``"size"`` or
            ``"power,size"``; needs ``outage_method="quadrature"``.
        allocate_window: sizes searched around the last step's, [0, 512] (default 2).
        render_mode: None or ``"rgb_array"``; render_size: (width, height) px in [64, 4096].

    Change times are checked at the control instants ``k dt``: a change due at ``t`` takes
    effect at the first step ending at or after ``t``.

    ``info`` (reset and step): ``outage``, ``outage_stderr``, ``worst_slot``, ``qos``,
    per-slot arrays (length m_u) ``per_link_outage``, ``per_link_stderr``, ``sbs_positions``
    (m), ``active_mask``; ``n_sbs``, ``outage_seed``, ``position`` (m), ``velocity`` (m/s),
    ``time_s``, ``next_change_s``, ``time_to_change_s``, ``topology_changes`` (this episode),
    ``target`` (m: the commanded waypoint; at reset, and in the other action modes, the
    position), and on steps ``changed`` (a change took effect in this step), ``acceleration``
    (m/s^2 applied; the mean over the sub-steps in waypoint mode), ``max_accel`` (the largest
    acceleration applied in the step, m/s^2), ``braked`` (axes on which the braking constraint
    changed the command, in any sub-step), ``stopped`` (axes a boundary stopped: always False
    here, kept for the paper variant's key) and ``path`` (positions within the step: the
    tracker's sub-steps in waypoint mode). With ``allocate`` also per-slot ``allocation_pt_w``
    (W) and ``allocation_n_uav`` (0 where no SBS) and ``allocation_evaluations`` (all-link
    quadrature evaluations of this step's allocation).
    """

    def __init__(
        self,
        scenario: Scenario | None = None,
        horizon_changes: int = 3,
        start: Any = None,
        outage_samples: int = REWARD_SAMPLES,
        outage_seed: int | None = None,
        geometry: Geometry = DEFAULT_GEOMETRY,
        outage_method: Method = REWARD_METHOD,
        render_mode: str | None = None,
        render_size: tuple[int, int] = (480, 480),
        action: str = "acceleration",
        sbs: Any = None,
        horizon_steps: int | None = None,
        allocate: str | None = None,
        allocate_window: int = DEFAULT_ALLOCATE_WINDOW,
    ) -> None:
        self._init_common(scenario, outage_samples, geometry, outage_method, outage_seed, render_mode, render_size)
        sc = self.scenario
        self.allocate = check_allocate(allocate)
        if self.allocate is not None and self.outage_method != "quadrature":
            raise ValueError(
                f"allocate = {allocate!r} needs outage_method='quadrature' (the allocation's objective), "
                f"got {self.outage_method!r}"
            )
        self.allocate_window = check_int("allocate_window", allocate_window, 0, 512)
        self._cold = True
        self.horizon_changes = check_int("horizon_changes", horizon_changes, 1, 10**6)
        self.horizon_steps = None if horizon_steps is None else check_int("horizon_steps", horizon_steps, 1, 10**6)
        self.start = None if start is None else check_flight_point(sc, "start", start)
        self.action_mode = check_choice("action", action, ACTION_MODES)
        self.fixed_sbs = None if sbs is None else check_sbs(sc, "sbs", sbs)
        if self.fixed_sbs is not None and self.horizon_steps is None:
            raise ValueError("horizon_steps = None is out of range with a fixed sbs: allowed an integer in [1, 1e6]")
        self.obs_size = observation_size(sc, with_target=self.action_mode == "waypoint")
        self.observation_space = spaces.Box(-1.0, 1.0, shape=(self.obs_size,), dtype=np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(3,), dtype=np.float32)
        self._pos = np.array([sc.area_m / 2.0, sc.area_m / 2.0, (sc.h_min + sc.h_max) / 2.0])
        self._vel = np.zeros(3)
        self._target = self._pos.copy()
        self._t = 0.0
        self._steps = 0
        self._n_changes = 0
        self._topology: TopologyProcess | None = None
        self._pending: tuple[bool, StepDetails] | None = None
        self._outcome: tuple[Outcomes, int] | None = None

    # -- gymnasium API ----------------------------------------------------------------------

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        self.begin_episode(seed)
        return self.finish_reset(self.outcomes([self.outage_state()]))

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        self.prepare_step(action)
        return self.finish_step(self.outcomes([self.outage_state()]))

    # -- the two halves of reset and step (the vector env batches the outage in between) --

    def outcomes(self, states: list[State], owners: list[UavThzEnv] | None = None) -> Outcomes:
        """The outage at ``states`` with this env's settings and outage seed, in one core
        call; with ``allocate``, the allocation's outage of each state, warm started from the
        last step of ``owners[k]`` (default this env), one by one."""
        if self.allocate is None:
            return evaluate_states(self, states, self._outage_seed)
        who = [self] * len(states) if owners is None else owners
        results = [env.evaluate(*job_of(state)) for env, state in zip(who, states, strict=True)]
        return outcomes_of_results(self, states, results)

    def outage_state(self) -> State:
        """What the outage and observation of the current state depend on (arrays that are
        rebound, never changed in place, except the topology's, which a change updates)."""
        topo = self._process()
        return self._pos, self._vel, self._target, topo.positions, topo.active

    def begin_episode(self, seed: int | None) -> None:
        """Draws the new episode's state (the outage of its first observation comes next)."""
        super().reset(seed=seed)
        sc, rng = self.scenario, self.np_random
        self._draw_outage_seed()
        if self.start is None:
            self._pos = np.array(
                [rng.uniform(0.0, sc.area_m), rng.uniform(0.0, sc.area_m), rng.uniform(sc.h_min, sc.h_max)]
            )
        else:
            self._pos = self.start.copy()
        self._vel = np.zeros(3)
        self._target = self._pos.copy()
        self._t = 0.0
        self._steps = 0
        self._n_changes = 0
        self._topology = TopologyProcess(sc, rng, start_time_s=0.0, sbs=self.fixed_sbs, changes=self.fixed_sbs is None)
        self._path = [self._pos.copy()]
        self._pending = None
        self._outcome = None
        self._cold = True  # the first allocation of an episode searches every size

    def finish_reset(self, outcomes: Outcomes, row: int = 0) -> tuple[np.ndarray, dict[str, Any]]:
        """The first observation and info of the episode, from row ``row`` of ``outcomes``."""
        self._take(outcomes, row)
        self._cold = False
        return outcomes.obs[row], self._info()

    def prepare_step(self, action: Any, checked: bool = False) -> None:
        """Moves the UAV and the clock and applies due topology changes (the outage of the
        new state comes next). ``checked``: ``action`` is already what :func:`check_action`
        returns (the vector env checks every copy's at once)."""
        self._process()
        a = action if checked else check_action(action, (3,))
        if core_moves(self.action_mode):
            pos, vel, acc, peak, stopped, braked = move_many(
                self.scenario, self.action_mode, self._pos[None, :], self._vel[None, :], a[None, :]
            )
            self.advance(pos[0], vel[0], None, (stopped[0], acc[0], peak.tolist()[0], braked[0], pos))
            return
        move = actuate(self.scenario, self.action_mode, self._pos, self._vel, a)
        details = (move.stopped, move.acceleration, move.max_accel, move.braked, move.path)
        self.advance(move.position, move.velocity, move.target, details)

    def advance(
        self, position: np.ndarray, velocity: np.ndarray, target: np.ndarray | None, details: StepDetails
    ) -> None:
        """Binds the step's end state (``target``: the commanded waypoint, None in the other
        modes), moves the clock and applies the topology changes due by the new time."""
        process = self._process()
        self._pos, self._vel = position, velocity
        self._target = position.copy() if target is None else target
        self._steps += 1
        self._t = self._steps * self.scenario.dt  # from the step count: no drift of a running sum
        changes = process.advance_to(self._t)
        self._n_changes += len(changes)
        self._path.append(position)  # never changed in place: each step binds a new array
        self._pending = (bool(changes), details)

    def finish_step(self, outcomes: Outcomes, row: int = 0) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """The step's observation, reward, terminated, truncated and info, from row ``row`` of ``outcomes``."""
        self._take(outcomes, row)
        info = self._info()
        if self._pending is None:
            raise RuntimeError("finish_step() needs a prepare_step() first")
        changed, (stopped, acceleration, max_accel, braked, path) = self._pending
        info.update(
            changed=changed,
            stopped=stopped,
            acceleration=acceleration,
            max_accel=max_accel,
            braked=braked,
            path=path,
        )
        return outcomes.obs[row], reward_of(outcomes.worst[row]), False, self.truncation_due, info

    def _take(self, outcomes: Outcomes, row: int) -> None:
        self._outcome = (outcomes, row)
        # the result object is built when asked for (last_result), except the allocation's
        self._last = None if outcomes.results is None else outcomes.results[row]

    _STATE = (
        "_pos",
        "_vel",
        "_target",
        "_t",
        "_steps",
        "_n_changes",
        "_topology",
        "_path",
        "_pending",
        "_outage_seed",
        "_last",
        "_outcome",
        "_cold",
    )

    def evaluate(self, position: np.ndarray, sbs: np.ndarray, slots: np.ndarray) -> OutageResult:
        """The outage at ``position``: the core's (see the base class), or with ``allocate`` the
        outage after the allocation there, warm started from the last step's."""
        if self.allocate is None:
            return super().evaluate(position, sbs, slots)
        power, size = self.allocate
        last = getattr(self._last, "allocation", None) if not self._cold else None
        warm = last if last is not None and np.array_equal(last.antennas, slots) else None
        a = allocate(
            self.scenario,
            position,
            sbs,
            power,
            size,
            antennas=[int(v) for v in slots],
            geometry=self.geometry,
            rtol=REWARD_QUADRATURE_RTOL,
            least_power=False,  # the reward needs the max only
            start=warm,
            size_window=self.allocate_window if warm is not None and size else None,
        )
        fields = {f.name: getattr(a.after, f.name) for f in dataclasses.fields(OutageResult)}
        return AllocatedOutage(**fields, allocation=a)

    def snapshot(self) -> dict[str, Any]:
        """The episode state (not the generator), for the vector env's same-step autoreset.
        ``begin_episode`` rebinds every one of these fields (it never mutates the old
        objects), so a snapshot taken before it keeps the ended episode intact."""
        return {name: getattr(self, name) for name in self._STATE}

    def restore(self, state: dict[str, Any]) -> None:
        for name, value in state.items():
            setattr(self, name, value)

    # -- pieces -------------------------------------------------------------------------------

    @property
    def last_result(self) -> OutageResult:
        """The outage at the current position (after ``reset``)."""
        if self._last is None:
            if self._outcome is None:
                raise RuntimeError("call reset() first")
            outcomes, row = self._outcome
            self._last = outcomes.result(row, self._layout()[0], self)
        return self._last

    @property
    def truncation_due(self) -> bool:
        """Whether the episode has reached its ``horizon_changes``-th topology change
        (or its ``horizon_steps``-th step)."""
        if self.horizon_steps is not None and self._steps >= self.horizon_steps:
            return True
        return self._n_changes >= self.horizon_changes

    @property
    def position(self) -> np.ndarray:
        return self._pos.copy()

    @property
    def velocity(self) -> np.ndarray:
        return self._vel.copy()

    @property
    def time_s(self) -> float:
        return self._t

    @property
    def topology(self) -> TopologyProcess:
        """The current episode's change process (its ``changes`` list is the history)."""
        return self._process()

    def _process(self) -> TopologyProcess:
        if self._topology is None:
            raise RuntimeError("call reset() before step()")
        return self._topology

    def _layout(self) -> tuple[np.ndarray, np.ndarray, SlotLayout]:
        """The current topology's slots, active positions and info layout, rebuilt only when
        the topology changed (a new process, or a change applied to it)."""
        topo = self._process()
        key = (topo, len(topo.changes))
        cached = getattr(self, "_layout_cache", None)
        if cached is None or cached[0][0] is not topo or cached[0][1] != key[1]:
            slots, sbs = topo.slots, topo.active_positions
            cached = (key, (slots, sbs, SlotLayout.of(self.scenario.m_u, slots, sbs)))
            self._layout_cache = cached
        return cached[1]

    def _info(self) -> dict[str, Any]:
        topo = self._process()
        slots, _, layout = self._layout()
        if self._outcome is None:
            raise RuntimeError("call reset() first")
        out, i = self._outcome
        # the keys and values of _slot_info, from the outcome's rows
        info = {
            "outage": out.worst[i],
            "outage_stderr": out.worst_stderr[i],
            "worst_slot": out.worst_slot[i],
            "qos": out.qos[i],
            "per_link_outage": out.per_link[i].copy(),
            "per_link_stderr": out.stderr[i].copy(),
            "active_mask": layout.mask.copy(),
            "sbs_positions": layout.positions.copy(),
            "n_sbs": len(slots),
            "outage_seed": self._outage_seed,
            "position": self._pos.copy(),
            "velocity": self._vel.copy(),
            "target": self._target.copy(),
            "time_s": self._t,
            "next_change_s": topo.next_change_s,
            "time_to_change_s": topo.next_change_s - self._t,
            "topology_changes": self._n_changes,
        }
        alloc = None if out.results is None else getattr(out.results[i], "allocation", None)
        if alloc is not None:
            m_u = self.scenario.m_u
            pt, n = np.zeros(m_u), np.zeros(m_u, dtype=np.int64)
            pt[slots] = alloc.pt_w
            n[slots] = alloc.n_uav
            info.update(allocation_pt_w=pt, allocation_n_uav=n, allocation_evaluations=alloc.evaluations)
        return info

    def _current_sbs(self) -> np.ndarray:
        return self._topology.active_positions if self._topology is not None else np.zeros((0, 2))

    def _time_s(self) -> float:
        return self._t


def job_of(state: State) -> Job:
    """The ``(uav, sbs, antennas)`` outage job of a state (the SBSs of its active slots)."""
    position, _, _, slot_positions, active = state
    return position, slot_positions[active], np.flatnonzero(active)
