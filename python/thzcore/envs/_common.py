"""What both env variants share: argument checks, the outage call, reward,
observation scaling, the ``info`` dict and rendering."""

from __future__ import annotations

import abc
import dataclasses
from typing import Any

import gymnasium as gym
import numpy as np

from .. import _core
from .._checks import check_choice, check_int, finite_array
from ..channel import GEOMETRIES, Geometry
from ..outage import METHODS, REWARD_QUADRATURE_RTOL, Method, OutageResult, outage
from ..scenario import Scenario
from .render import render_scene

MAX_SEED = _core.MAX_SEED


# -- argument checks (ValueError naming the argument and its range; TypeError for wrong types) --


def check_scenario(scenario: Any) -> Scenario:
    if scenario is None:
        return Scenario()
    if not isinstance(scenario, Scenario):
        raise TypeError(f"scenario must be a thzcore.Scenario, got {type(scenario).__name__}")
    return scenario


def check_seed(name: str, value: Any) -> int | None:
    return None if value is None else check_int(name, value, 0, MAX_SEED)


def check_render_size(value: Any) -> tuple[int, int]:
    try:
        w, h = value
    except (TypeError, ValueError):
        raise TypeError(f"render_size must be a (width, height) pair of ints, got {value!r}") from None
    return check_int("render_size[0]", w, 64, 4096), check_int("render_size[1]", h, 64, 4096)


def check_sbs(scenario: Scenario, name: str, value: Any) -> np.ndarray:
    """SBS ground positions (M, 2), 1 <= M <= m_u, inside ``[0, W]^2``."""
    s = finite_array(name, value, "(M, 2)")
    if s.ndim != 2 or s.shape[1] != 2 or not 1 <= s.shape[0] <= scenario.m_u:
        raise ValueError(f"{name} must have shape (M, 2) with M in [1, {scenario.m_u}] (m_u), got {s.shape}")
    w = scenario.area_m
    if np.any(s < 0.0) or np.any(s > w):
        raise ValueError(f"{name} is out of range: allowed coordinates in [0, {w}] m")
    return s


def check_action(action: Any, shape: tuple[int, ...]) -> np.ndarray:
    """The agent's action: finite, the right shape, every component in [-1, 1]
    (the action space; out-of-space actions are refused, not clipped). A new float64 array."""
    a = np.array(action, dtype=np.float64)
    if a.shape != shape:
        raise ValueError(f"action must have shape {shape}, got {a.shape}")
    values = a.ravel().tolist()
    # comparisons on plain floats (a NaN fails both): no numpy reduction per step
    if not all(-_ACTION_LIMIT <= v <= _ACTION_LIMIT for v in values):
        raise ValueError(f"action = {a.tolist()} is out of range: allowed finite components in [-1, 1]")
    if any(v < -1.0 or v > 1.0 for v in values):
        return np.clip(a, -1.0, 1.0)  # only float32 round-off beyond +-1 reaches this clip
    return a


def check_actions(actions: Any, n: int) -> np.ndarray:
    """:func:`check_action` for ``n`` actions of 3 at once: (n, 3) float64, the same rows
    (a bad one raises the same error, before anything moves)."""
    a = np.array(actions, dtype=np.float64)
    if a.shape != (n, 3):
        raise ValueError(f"actions must have shape ({n}, 3), got {a.shape}")
    inside = np.abs(a) <= _ACTION_LIMIT  # False for NaN
    if not inside.all():
        check_action(a[int(np.flatnonzero(~inside.all(axis=1))[0])], (3,))
    return np.clip(a, -1.0, 1.0)


_ACTION_LIMIT = 1.0 + 1e-6
"""Largest action component accepted (float32 round-off of 1), clipped to 1."""


# The observation pieces live in thzcore.observation (no gymnasium needed to fly a pilot).


def summary(result: OutageResult) -> tuple[float, int, bool]:
    """``(result.max, result.argmax, result.qos)`` in one pass over plain floats (the first
    worst link on ties, as ``np.argmax``)."""
    values = result.per_link.tolist()
    worst = max(values)
    th = result.p_out_th
    return worst, values.index(worst), all(v < th for v in values)


@dataclasses.dataclass(frozen=True)
class SlotLayout:
    """What the ``info`` of a topology repeats at every step: the active mask and the SBS
    positions by antenna slot (m_u entries; zero where no SBS)."""

    mask: np.ndarray
    positions: np.ndarray

    @classmethod
    def of(cls, m_u: int, slots: np.ndarray, sbs: np.ndarray) -> SlotLayout:
        mask = np.zeros(m_u, dtype=bool)
        mask[slots] = True
        positions = np.zeros((m_u, 2))
        positions[slots] = sbs
        return cls(mask, positions)


class UavThzBase(gym.Env[np.ndarray, np.ndarray], metaclass=abc.ABCMeta):
    """Shared machinery of :class:`UavThzPaperEnv` and :class:`UavThzEnv` (not registered)."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 4}
    _pos: np.ndarray

    def _init_common(
        self,
        scenario: Scenario | None,
        outage_samples: int,
        geometry: Geometry,
        outage_method: Method,
        outage_seed: int | None,
        render_mode: str | None,
        render_size: tuple[int, int],
    ) -> None:
        self.scenario = check_scenario(scenario)
        self.outage_samples = check_int("outage_samples", outage_samples, 1, _core.MAX_SAMPLES)
        self.geometry = check_choice("geometry", geometry, tuple(GEOMETRIES))
        self.outage_method = check_choice("outage_method", outage_method, tuple(METHODS))
        # The settings every outage call of this env passes on (its samples and seed aside).
        self.outage_options: dict[str, Any] = {"method": self.outage_method}
        if self.outage_method == "quadrature":
            self.outage_options["rtol"] = REWARD_QUADRATURE_RTOL
        self.fixed_outage_seed = check_seed("outage_seed", outage_seed)
        self.render_mode = check_choice("render_mode", render_mode, (None, *self.metadata["render_modes"]))
        self.render_size = check_render_size(render_size)
        self._outage_seed = 0
        self._path: list[np.ndarray] = []
        self._last: OutageResult | None = None

    def _draw_outage_seed(self) -> None:
        """Common random numbers: one seed for every outage estimate of the episode,
        so the reward differences between steps are not fresh Monte Carlo noise."""
        if self.fixed_outage_seed is not None:
            self._outage_seed = self.fixed_outage_seed
        else:
            self._outage_seed = int(self.np_random.integers(0, MAX_SEED))

    @property
    def outage_seed(self) -> int:
        """Seed of the outage draws in the current episode."""
        return self._outage_seed

    def evaluate(self, position: np.ndarray, sbs: np.ndarray, slots: np.ndarray) -> OutageResult:
        """The core's outage at ``position`` with this episode's seed and the env's settings."""
        return outage(
            self.scenario,
            position,
            sbs,
            samples=self.outage_samples,
            seed=self._outage_seed,
            geometry=self.geometry,
            antennas=slots,
            **self.outage_options,
        )

    def _slot_info(
        self, result: OutageResult, slots: np.ndarray, sbs: np.ndarray, layout: SlotLayout | None = None
    ) -> dict[str, Any]:
        """Per-slot (= per UAV antenna) arrays of length m_u; entries of inactive slots are 0.
        ``layout``: the topology's mask and per-slot positions, when the caller keeps them."""
        m_u = self.scenario.m_u
        if layout is None:
            layout = SlotLayout.of(m_u, slots, sbs)
        per_link = np.zeros(m_u)
        per_link[slots] = result.per_link
        stderr = np.zeros(m_u)
        stderr[slots] = result.stderr
        worst, argmax, qos = summary(result)
        return {
            "outage": worst,
            "outage_stderr": float(result.stderr[argmax]),
            "worst_slot": int(slots[argmax]),
            "qos": qos,
            "per_link_outage": per_link,
            "per_link_stderr": stderr,
            "active_mask": layout.mask.copy(),
            "sbs_positions": layout.positions.copy(),
            "n_sbs": int(len(slots)),
            "outage_seed": self._outage_seed,
        }

    @property
    def last_result(self) -> OutageResult:
        """The outage at the current position (after ``reset``)."""
        if self._last is None:
            raise RuntimeError("call reset() first")
        return self._last

    @abc.abstractmethod
    def _current_sbs(self) -> np.ndarray:
        """(M_s, 2) positions of the SBSs served now."""

    @abc.abstractmethod
    def _time_s(self) -> float:
        """Mission time now, s."""

    def render(self) -> np.ndarray | None:
        if self.render_mode != "rgb_array":
            return None
        w, h = self.render_size
        sbs = self._current_sbs()
        title = ""
        if self._last is not None:
            title = f"t = {self._time_s():.0f} s, P_out = {self._last.max:.3g}, M_s = {len(sbs)}"
        path = np.array(self._path) if self._path else self._pos[None, :]
        return render_scene(self.scenario, path, sbs, w, h, title)
