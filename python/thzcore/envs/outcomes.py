"""The outage of N full-variant copies at their current states, with their observations,
as arrays over the copies: one batched core call (``rust/python/env.rs``) instead of one
result object, one observation and one summary per copy.

The core returns the outage by antenna slot, each copy's network summary (worst link,
its slot and error, QoS) and the observation's geometric numbers; numpy adds the
log-outage entries (its logarithm, as :func:`thzcore.observation.full_observation` takes
it) and the clip, for all copies at once. The numbers are those of ``thzcore.outage`` and
``full_observation`` bit for bit (tests/test_env_outcomes.py).
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from .. import _core
from ..observation import LOG10_FLOOR, full_observation, global_size
from ..outage import P_FLOOR, OutageResult

if TYPE_CHECKING:
    from .full import UavThzEnv


class Outcomes:
    """Per-copy arrays (row i is copy i): ``obs`` (N, size) float32; ``per_link``,
    ``stderr``, ``p_los``, ``outage_given_los`` (N, m_u) by slot, 0 where no SBS; and
    lists of plain Python values ``samples``, ``worst`` (network outage), ``worst_slot``,
    ``worst_stderr``, ``qos``. ``results``: the result objects when they came first
    (the allocation's), else None."""

    __slots__ = (
        "obs",
        "per_link",
        "stderr",
        "p_los",
        "outage_given_los",
        "samples",
        "worst",
        "worst_slot",
        "worst_stderr",
        "qos",
        "results",
    )

    def __init__(
        self,
        obs: np.ndarray,
        per_link: np.ndarray,
        stderr: np.ndarray,
        p_los: np.ndarray,
        outage_given_los: np.ndarray,
        samples: list[int],
        worst: list[float],
        worst_slot: list[int],
        worst_stderr: list[float],
        qos: list[bool],
        results: Sequence[OutageResult] | None = None,
    ) -> None:
        self.obs, self.per_link, self.stderr = obs, per_link, stderr
        self.p_los, self.outage_given_los, self.samples = p_los, outage_given_los, samples
        self.worst, self.worst_slot, self.worst_stderr, self.qos = worst, worst_slot, worst_stderr, qos
        self.results = results

    def result(self, i: int, slots: np.ndarray, env: UavThzEnv) -> OutageResult:
        """Copy ``i``'s outage as the :class:`thzcore.outage.OutageResult` ``thzcore.outage``
        returns (links in slot order)."""
        if self.results is not None:
            return self.results[i]
        return OutageResult(
            per_link=self.per_link[i, slots],
            stderr=self.stderr[i, slots],
            p_los=self.p_los[i, slots],
            outage_given_los=self.outage_given_los[i, slots],
            samples=self.samples[i],
            seed=env.outage_seed,
            geometry=env.geometry,
            method=env.outage_method,
            p_out_th=env.scenario.p_out_th,
        )


def _observations(raw: np.ndarray, per_link: np.ndarray, active: np.ndarray, with_target: bool) -> np.ndarray:
    """``raw`` (the core's geometric numbers, -1 already in the log-outage entry of every
    absent slot) with each active slot's log-outage entry, clipped, float32. In place, with
    ``full_observation``'s operations in its order (``1 - 2 log10(max(P, floor)) / log10(floor)``)."""
    entry = np.maximum(per_link, P_FLOOR)
    np.log10(entry, out=entry)
    np.multiply(entry, 2.0, out=entry)
    np.divide(entry, LOG10_FLOOR, out=entry)
    np.subtract(1.0, entry, out=entry)
    np.copyto(raw[:, global_size(with_target) + 3 :: 4], entry, where=active)
    np.maximum(raw, -1.0, out=raw)  # the clip (round-off only), as full_observation's
    np.minimum(raw, 1.0, out=raw)
    obs: np.ndarray = raw.astype(np.float32)
    return obs


State = tuple[np.ndarray, np.ndarray, "np.ndarray | None", np.ndarray, np.ndarray]
"""What the outage and the observation of one copy depend on: position (3,), velocity (3,),
the commanded waypoint (3,) or None, and the topology's slot positions (m_u, 2) and active
slots (m_u,) (:meth:`thzcore.envs.UavThzEnv.outage_state`)."""


def evaluate_states(env: UavThzEnv, states: Sequence[State], seed: int, where: Sequence[str] | None = None) -> Outcomes:
    """The outage of every state in ``states``, in one core call with ``env``'s settings
    (method, samples, geometry, tolerance, action mode) and outage ``seed``.
    ``where[k]``: how a warning names state k (default: not at all)."""
    with_target = env.action_mode == "waypoint"
    if len(states) == 1:  # (1, ...) views of the state's arrays, all C-contiguous
        position, velocity, target, slots, on = states[0]
        positions, velocities, slot_positions, active = position[None], velocity[None], slots[None], on[None]
        targets = target[None] if with_target and target is not None else None
    else:
        positions = np.array([s[0] for s in states])
        velocities = np.array([s[1] for s in states])
        targets = np.array([s[2] for s in states]) if with_target else None
        slot_positions = np.array([s[3] for s in states])
        active = np.array([s[4] for s in states])
    raw, per_link, stderr, p_los, given_los, samples, worst, worst_slot, worst_stderr, qos, unconverged = (
        _core.env_evaluate(
            env.scenario.core,
            positions,
            velocities,
            targets,
            slot_positions,
            active,
            env.outage_method,
            env.outage_samples,
            seed,
            env.geometry,
            env.outage_options.get("rtol"),
        )
    )
    for k, levels, directions, error in unconverged:
        warnings.warn(
            f"quadrature outage{'' if where is None else where[k]} did not reach the tolerance by level {levels} "
            f"({directions} directions); error estimate {error:.3g} is in stderr",
            RuntimeWarning,
            stacklevel=3,
        )
    return Outcomes(
        _observations(raw, per_link, active, with_target),
        per_link,
        stderr,
        p_los,
        given_los,
        samples,
        worst,
        worst_slot,
        worst_stderr,
        qos,
    )


def outcomes_of_results(env: UavThzEnv, states: Sequence[State], results: Sequence[OutageResult]) -> Outcomes:
    """The :class:`Outcomes` of results computed one by one (the allocation's) at ``states``:
    the numbers :func:`evaluate_states` gives for the core's own outage."""
    m_u = env.scenario.m_u
    n = len(states)
    per_link, stderr, p_los, given_los = per_slot = [np.zeros((n, m_u)) for _ in range(4)]
    obs: list[np.ndarray] = []
    worst: list[float] = []
    worst_slot: list[int] = []
    worst_stderr: list[float] = []
    qos: list[bool] = []
    for i, ((position, velocity, target, slot_positions, active), res) in enumerate(zip(states, results, strict=True)):
        slots = np.flatnonzero(active)
        for table, values in zip(per_slot, (res.per_link, res.stderr, res.p_los, res.outage_given_los), strict=True):
            table[i, slots] = values
        values = res.per_link.tolist()
        top = max(values)
        k = values.index(top)
        worst.append(top)
        worst_slot.append(int(slots[k]))
        worst_stderr.append(float(res.stderr[k]))
        qos.append(all(v < res.p_out_th for v in values))
        waypoint = target if env.action_mode == "waypoint" else None
        obs.append(full_observation(env.scenario, position, velocity, slot_positions, active, res.per_link, waypoint))
    return Outcomes(
        np.array(obs),
        per_link,
        stderr,
        p_los,
        given_los,
        [int(r.samples) for r in results],
        worst,
        worst_slot,
        worst_stderr,
        qos,
        results=list(results),
    )
