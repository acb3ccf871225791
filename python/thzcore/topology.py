"""The SBS change process of docs/model.md#network-dynamics, held in ``m_u`` antenna slots.

Slot ``j`` is UAV antenna ``j``. An active SBS occupies one slot for its whole life:
a disconnecting SBS frees its slot, a connecting SBS takes the lowest free slot.
The core is told the assignment through ``antennas=`` (the slot indices), so an SBS
keeps its antenna across changes and a learner sees it at the same place in the
observation.

Every draw comes from the numpy ``Generator`` given to the constructor, in a fixed
order, so the same generator state gives the same process.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from .outage import initial_topology
from .scenario import Scenario


@dataclasses.dataclass(frozen=True)
class TopologyChange:
    """One applied change: when it was due, which slots left and which joined."""

    time_s: float
    disconnected: tuple[int, ...]
    connected: tuple[int, ...]
    n_active: int


class TopologyProcess:
    """Active SBS set and its seeded change times (docs/model.md#network-dynamics).

    * Initial ``M_s`` uniform in ``{m_s_min .. m_u}``, positions uniform in the area.
    * Inter-change times ``T ~ U[t_min, t_max]`` s. The k-th change is due at
      ``t_k = t_{k-1} + T_k`` (``t_0`` = the start time); the env applies it at the
      first control instant ``>= t_k``, and ``t_{k+1}`` is drawn from ``t_k`` (not from
      the control instant) so the change times keep their exact law.
    * At a change: ``m_d`` uniform in ``{0 .. min(m_d_max, M_s - m_s_min)}`` active
      SBSs, chosen uniformly without replacement, disconnect; then ``m_c`` uniform in
      ``{max(0, m_s_min - (M_s - m_d)) .. m_u - (M_s - m_d)}`` new SBSs connect at
      uniform positions in the area. (``m_d`` and ``m_c`` may both be 0: the change
      happens and leaves the set as it was.)
    """

    def __init__(
        self,
        scenario: Scenario,
        rng: np.random.Generator,
        start_time_s: float = 0.0,
        sbs: np.ndarray | None = None,
        changes: bool = True,
    ):
        """``sbs``: optional (M_s, 2) initial positions (m) instead of the random draw;
        they take slots ``0..M_s-1``. The change times are drawn in either case, unless
        ``changes`` is False: then the topology never changes (``next_change_s`` is
        infinite) and nothing is drawn after the initial topology."""
        self.scenario = scenario
        self.rng = rng
        m_u = scenario.m_u
        self.positions = np.zeros((m_u, 2))
        self.active = np.zeros(m_u, dtype=bool)
        sbs = initial_topology(scenario, rng) if sbs is None else np.asarray(sbs, dtype=np.float64)
        n = sbs.shape[0]
        self.positions[:n] = sbs
        self.active[:n] = True
        self.changes: list[TopologyChange] = []
        self.next_change_s = float(start_time_s) + self._draw_interval() if changes else math.inf

    def _draw_interval(self) -> float:
        return float(self.rng.uniform(self.scenario.t_min, self.scenario.t_max))

    @property
    def n_active(self) -> int:
        return int(self.active.sum())

    @property
    def slots(self) -> np.ndarray:
        """Indices of the active slots (= UAV antennas), ascending."""
        return np.flatnonzero(self.active)

    @property
    def active_positions(self) -> np.ndarray:
        """(M_s, 2) positions of the active SBSs in slot order, m."""
        return self.positions[self.active].copy()

    def advance_to(self, time_s: float) -> list[TopologyChange]:
        """Applies every change due at or before ``time_s``; returns them (often none)."""
        applied = []
        while self.next_change_s <= time_s:
            applied.append(self._change(self.next_change_s))
            self.next_change_s += self._draw_interval()
        return applied

    def _change(self, due_s: float) -> TopologyChange:
        sc, rng = self.scenario, self.rng
        m_s = self.n_active
        m_d = int(rng.integers(0, min(sc.m_d_max, m_s - sc.m_s_min) + 1))
        leaving = rng.choice(self.slots, size=m_d, replace=False) if m_d else np.zeros(0, dtype=int)
        self.active[leaving] = False
        self.positions[leaving] = 0.0
        kept = m_s - m_d
        m_c = int(rng.integers(max(0, sc.m_s_min - kept), sc.m_u - kept + 1))
        joining = np.flatnonzero(~self.active)[:m_c]
        self.positions[joining] = rng.uniform(0.0, sc.area_m, size=(m_c, 2))
        self.active[joining] = True
        change = TopologyChange(
            time_s=due_s,
            disconnected=tuple(sorted(int(j) for j in leaving)),
            connected=tuple(int(j) for j in joining),
            n_active=self.n_active,
        )
        self.changes.append(change)
        return change
