"""What a pilot sees: the full variant's observation vector, built from plain numpy state.

Pure numpy (no gymnasium, no torch), so a trained pilot can fly from the base install
(:mod:`thzcore.pilot`) on exactly the observation it was trained on
(:class:`thzcore.envs.UavThzEnv`).
"""

from __future__ import annotations

import math

import numpy as np

from .outage import P_FLOOR
from .scenario import Scenario

LOG10_FLOOR = math.log10(P_FLOOR)
SLOT_FEATURES = 4
"""Numbers per antenna slot in the observation: relative x, relative y, mask, log-outage."""
GLOBAL_FEATURES = 6
"""Numbers before the slots: normalised position (3) and velocity / v_max (3), then, with
the waypoint action, the commanded waypoint (3, normalised like the position)."""
TARGET_FEATURES = 3
ABSENT_SLOT = (0.0, 0.0, 0.0, -1.0)
"""The slot features of an antenna without an SBS."""


def normalised_position(scenario: Scenario, p: np.ndarray) -> np.ndarray:
    """x, y: ``2 x / W - 1``; z: ``2 (z - h_min) / (h_max - h_min) - 1``; all in [-1, 1]."""
    w = scenario.area_m
    return np.array(
        [
            2.0 * p[0] / w - 1.0,
            2.0 * p[1] / w - 1.0,
            2.0 * (p[2] - scenario.h_min) / (scenario.h_max - scenario.h_min) - 1.0,
        ]
    )


def position_from_normalised(scenario: Scenario, q: np.ndarray) -> np.ndarray:
    """Inverse of :func:`normalised_position`, m."""
    w = scenario.area_m
    q = np.asarray(q, dtype=np.float64)
    return np.array(
        [
            (q[0] + 1.0) * w / 2.0,
            (q[1] + 1.0) * w / 2.0,
            scenario.h_min + (q[2] + 1.0) * (scenario.h_max - scenario.h_min) / 2.0,
        ]
    )


def normalised_log_outage(p_out: np.ndarray) -> np.ndarray:
    """``1 + log10(max(P, 1e-6)) / 3``, in [-1, 1]: P = 1 -> 1, P <= 1e-6 -> -1."""
    return np.asarray(1.0 - 2.0 * np.log10(np.maximum(p_out, P_FLOOR)) / LOG10_FLOOR, dtype=np.float64)


def global_size(with_target: bool) -> int:
    """Numbers before the slots: 6, or 9 with the commanded waypoint."""
    return GLOBAL_FEATURES + (TARGET_FEATURES if with_target else 0)


def observation_size(scenario: Scenario, with_target: bool = False) -> int:
    """Length of the full variant's observation (30 for ``m_u = 6``; 33 with the waypoint)."""
    return global_size(with_target) + SLOT_FEATURES * scenario.m_u


def full_observation(
    scenario: Scenario,
    position: np.ndarray,
    velocity: np.ndarray,
    slot_positions: np.ndarray,
    active: np.ndarray,
    per_link_outage: np.ndarray,
    target: np.ndarray | None = None,
) -> np.ndarray:
    """The full variant's observation (float32, in [-1, 1]).

    ``position``, ``velocity``: the UAV's (3,) state, m and m/s; ``slot_positions``
    (m_u, 2): SBS ground positions by antenna slot, m; ``active`` (m_u,) bool: which
    slots hold an SBS; ``per_link_outage``: the outage of each active slot at
    ``position``, in slot order; ``target``: the commanded waypoint (m) with the
    waypoint action, else None. See :class:`thzcore.envs.UavThzEnv` for the layout.
    """
    sc = scenario
    w, h_min, h_span, v_max = sc.area_m, sc.h_min, sc.h_max - sc.h_min, sc.v_max
    # Plain floats: the same operations as on float64 arrays, in the same order, at a
    # fraction of the cost per operation; the logarithm stays numpy's (its own kernel).
    px, py, pz = np.asarray(position, dtype=np.float64).tolist()
    vx, vy, vz = np.asarray(velocity, dtype=np.float64).tolist()
    values = [
        2.0 * px / w - 1.0,
        2.0 * py / w - 1.0,
        2.0 * (pz - h_min) / h_span - 1.0,
        vx / v_max,
        vy / v_max,
        vz / v_max,
    ]
    if target is not None:
        tx, ty, tz = np.asarray(target, dtype=np.float64).tolist()
        values += [2.0 * tx / w - 1.0, 2.0 * ty / w - 1.0, 2.0 * (tz - h_min) / h_span - 1.0]
    logs = np.log10(np.maximum(np.asarray(per_link_outage, dtype=np.float64), P_FLOOR)).tolist()
    sbs = np.asarray(slot_positions).tolist()
    k = 0
    for j, on in enumerate(np.asarray(active).tolist()):
        if on:
            sx, sy = sbs[j]
            values += [(sx - px) / w, (sy - py) / w, 1.0, 1.0 - 2.0 * logs[k] / LOG10_FLOOR]
            k += 1
        else:
            values += ABSENT_SLOT
    if k != len(logs):
        raise ValueError(f"per_link_outage has {len(logs)} entries for {k} active slots")
    # the clip only absorbs round-off; float32 as numpy casts it
    return np.array([-1.0 if v < -1.0 else (1.0 if v > 1.0 else v) for v in values], dtype=np.float32)
