"""Outage probability of every link (SPEC section 5): the user-facing estimator API."""

from __future__ import annotations

import dataclasses
import math
import warnings
from typing import Optional, Sequence

import numpy as np

from . import _core
from ._arrays import as_antennas, as_count, as_float_array
from .scenario import Scenario

DEFAULT_SAMPLES = 100_000
METHODS = ("mc", "quadrature")
"""Outage estimators: ``"mc"`` (Monte Carlo, the default) and ``"quadrature"``
(deterministic polar quadrature, ``rust/quadrature.rs``)."""
DEFAULT_RTOL = 1e-3
"""Default relative tolerance of ``method="quadrature"`` on every conditional outage."""
DEFAULT_ATOL = 1e-12
"""Default absolute tolerance of ``method="quadrature"`` on every conditional outage."""


class PerLinkSummary:
    """Network-level views of a result with ``per_link`` and ``stderr`` arrays
    (and ``p_out_th`` for ``qos``)."""

    @property
    def max(self) -> float:
        """Network outage max_i P_out,i."""
        return float(np.max(self.per_link))

    @property
    def argmax(self) -> int:
        """Index of the worst link."""
        return int(np.argmax(self.per_link))

    @property
    def max_stderr(self) -> float:
        """Standard error (or quadrature error estimate) of the worst link."""
        return float(self.stderr[self.argmax])

    @property
    def qos(self) -> bool:
        """Whether every link meets P_out,i < P_out,th."""
        return bool(np.all(self.per_link < self.p_out_th))


@dataclasses.dataclass(frozen=True)
class OutageResult(PerLinkSummary):
    """Outage of one topology seen from one UAV position."""

    per_link: np.ndarray
    """P_out,i of every link (LoS mixed in analytically)."""
    stderr: np.ndarray
    """Monte Carlo: standard error of ``per_link`` (0 when no draw was in outage:
    then the true value is below about 3 / samples). Quadrature: the error
    estimate of ``per_link`` (of the angular rule, from level differences or
    adaptive leaf estimates, plus the Rayleigh tail beyond the radial cut-offs),
    a bound on the actual error rather than a one-sigma figure."""
    p_los: np.ndarray
    """LoS probability of every link."""
    outage_given_los: np.ndarray
    """Pr[gamma_i < gamma_th | LoS]."""
    samples: int
    """Monte Carlo: fluctuation draws. Quadrature: SINR evaluations over all
    refinement levels, in units of one fluctuation point for all links (each link
    is integrated on its own, so this is single-link evaluations / M_s)."""
    seed: int
    """The seed passed (quadrature draws nothing and ignores it)."""
    geometry: str
    method: str
    p_out_th: float

    def to_dict(self) -> dict:
        return {
            "per_link": self.per_link.tolist(),
            "stderr": self.stderr.tolist(),
            "max": self.max,
            "argmax": self.argmax,
            "qos": self.qos,
            "p_los": self.p_los.tolist(),
            "outage_given_los": self.outage_given_los.tolist(),
            "samples": self.samples,
            "seed": self.seed,
            "geometry": self.geometry,
            "method": self.method,
        }


def _check_method(method: str) -> None:
    if not isinstance(method, str):
        raise TypeError(f"method must be a string, got {method!r}")
    if method not in METHODS:
        raise ValueError(f"method = {method!r} is out of range: allowed one of {', '.join(map(repr, METHODS))}")


def _tolerance(name: str, value, default: float, method: str, low: float) -> float:
    """A quadrature tolerance: ``None`` means the default; only ``method="quadrature"`` takes one."""
    if value is None:
        return default
    if method != "quadrature":
        raise ValueError(f"{name} applies only to method='quadrature' (got method={method!r})")
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise TypeError(f"{name} must be a real number, got {value!r}")
    value = float(value)
    high = _core.QUAD_MAX_TOL
    if not (math.isfinite(value) and low <= value <= high):
        raise ValueError(f"{name} = {value} is out of range: allowed [{low:g}, {high:g}]")
    return value


def _tolerances(method: str, rtol, atol) -> tuple[float, float]:
    return (
        _tolerance("rtol", rtol, DEFAULT_RTOL, method, 0.0),
        _tolerance("atol", atol, DEFAULT_ATOL, method, _core.QUAD_MIN_ATOL),
    )


def _checked(method: str, samples, seed, rtol, atol) -> tuple[int, int, float, float]:
    """The estimator settings every entry point takes, validated."""
    _check_method(method)
    samples = as_count("samples", samples, 1, _core.MAX_SAMPLES)
    seed = as_count("seed", seed, 0, 2**63 - 1)
    return (samples, seed, *_tolerances(method, rtol, atol))


def _result(d: dict, scenario: Scenario, seed: int, geometry: str, method: str) -> OutageResult:
    return OutageResult(
        per_link=d["per_link"],
        stderr=d["stderr"],
        p_los=d["p_los"],
        outage_given_los=d["outage_given_los"],
        samples=d["samples"],
        seed=seed,
        geometry=geometry,
        method=method,
        p_out_th=scenario.p_out_th,
    )


def _warn_unconverged(d: dict, where: str = "") -> None:
    if not d["converged"]:
        worst = float(np.max(np.concatenate([d["error_given_los"], d["error_given_nlos"]])))
        warnings.warn(
            f"quadrature outage{where} did not reach the tolerance by level {d['levels']} "
            f"({d['directions']} directions); error estimate {worst:.3g} is in stderr",
            RuntimeWarning,
            stacklevel=3,
        )


def outage(
    scenario: Scenario,
    uav,
    sbs,
    samples: int = DEFAULT_SAMPLES,
    seed: int = 0,
    geometry: str = "exact3d",
    antennas: Optional[Sequence[int]] = None,
    method: str = "mc",
    *,
    rtol: Optional[float] = None,
    atol: Optional[float] = None,
) -> OutageResult:
    """Outage probability of every link for a UAV at ``uav`` (3,) serving ``sbs`` (M_s, 2).

    ``method="mc"``: Monte Carlo over the shared fluctuation (``samples`` draws
    from ``seed``), parallel in Rust with the GIL released; bit-identical for the
    same seed whatever the thread count, and the same draws at every position
    (common random numbers).

    ``method="quadrature"``: deterministic polar quadrature over the fluctuation
    (``samples`` and ``seed`` are not used). Each link refines until its error
    estimate is within ``max(atol, rtol * q)`` for every conditional outage ``q``
    (LoS and, with ``nlos_loss_db``, NLoS); ``rtol`` in [0, 0.5] (default 1e-3),
    ``atol`` in [1e-15, 0.5] (default 1e-12). ``stderr`` then holds the error
    estimate; a ``RuntimeWarning`` says when the level cap or the work budget
    stopped it first.
    """
    samples, seed, rtol, atol = _checked(method, samples, seed, rtol, atol)
    args = (scenario.core, as_float_array("uav", uav), as_float_array("sbs", sbs))
    if method == "quadrature":
        d = _core.outage_quadrature(*args, geometry, as_antennas(antennas), rtol, atol)
        _warn_unconverged(d)
    else:
        d = _core.outage(*args, samples, seed, geometry, as_antennas(antennas))
    return _result(d, scenario, seed, geometry, method)


@dataclasses.dataclass(frozen=True)
class OutageBatch:
    """Outage at K UAV positions over one SBS set: arrays of shape (K, M_s)."""

    per_link: np.ndarray
    stderr: np.ndarray
    p_los: np.ndarray
    outage_given_los: np.ndarray
    samples: int
    seed: int
    geometry: str
    method: str = "mc"

    @property
    def max(self) -> np.ndarray:
        """Network outage at each position, (K,)."""
        return self.per_link.max(axis=1)

    @property
    def max_stderr(self) -> np.ndarray:
        """Standard error of the worst link at each position, (K,)."""
        return np.take_along_axis(self.stderr, self.per_link.argmax(axis=1)[:, None], axis=1)[:, 0]


def outage_many(
    scenario: Scenario,
    uavs,
    sbs,
    samples: int = DEFAULT_SAMPLES,
    seed: int = 0,
    geometry: str = "exact3d",
    antennas: Optional[Sequence[int]] = None,
    method: str = "mc",
    *,
    rtol: Optional[float] = None,
    atol: Optional[float] = None,
) -> OutageBatch:
    """Outage at many UAV positions ``uavs`` (K, 3) over one SBS set, in one parallel call,
    with the same fluctuation draws at every position (``method="mc"``) or by
    quadrature, each position refined to ``rtol``/``atol`` (see ``outage``)."""
    samples, seed, rtol, atol = _checked(method, samples, seed, rtol, atol)
    if method == "quadrature":
        return _quadrature_many(scenario, uavs, sbs, samples, seed, geometry, antennas, rtol, atol)
    d = _core.outage_positions(
        scenario.core,
        as_float_array("uavs", uavs),
        as_float_array("sbs", sbs),
        samples,
        seed,
        geometry,
        as_antennas(antennas),
    )
    return OutageBatch(
        per_link=d["per_link"],
        stderr=d["stderr"],
        p_los=d["p_los"],
        outage_given_los=d["outage_given_los"],
        samples=d["samples"],
        seed=seed,
        geometry=geometry,
    )


def _quadrature_many(scenario, uavs, sbs, samples, seed, geometry, antennas, rtol, atol) -> OutageBatch:
    uavs = as_float_array("uavs", uavs)
    if uavs.ndim != 2 or uavs.shape[1] != 3:
        raise ValueError(f"uavs has shape {uavs.shape}, expected (K, 3): x, y, z in m")
    sbs = as_float_array("sbs", sbs)
    antennas = as_antennas(antennas)
    out = _core.outage_quadrature_jobs(scenario.core, [(u, sbs, antennas) for u in uavs], geometry, rtol, atol)
    for k, d in enumerate(out):
        _warn_unconverged(d, f" at uavs[{k}]")
    m = sbs.shape[0]
    stack = lambda key: np.array([d[key] for d in out], dtype=np.float64).reshape(len(out), m)  # noqa: E731
    return OutageBatch(
        per_link=stack("per_link"),
        stderr=stack("stderr"),
        p_los=stack("p_los"),
        outage_given_los=stack("outage_given_los"),
        samples=int(sum(d["samples"] for d in out)),
        seed=seed,
        geometry=geometry,
        method="quadrature",
    )


def outage_jobs(
    scenario: Scenario,
    jobs: Sequence[tuple],
    samples: int = DEFAULT_SAMPLES,
    seed: int = 0,
    geometry: str = "exact3d",
    method: str = "mc",
    *,
    rtol: Optional[float] = None,
    atol: Optional[float] = None,
) -> list[OutageResult]:
    """Outage of independent topologies in one parallel call.

    ``jobs``: a sequence of ``(uav, sbs)`` or ``(uav, sbs, antennas)`` tuples.
    ``method``, ``rtol``, ``atol`` as for ``outage``.
    """
    samples, seed, rtol, atol = _checked(method, samples, seed, rtol, atol)
    prepared = []
    for k, job in enumerate(jobs):
        if len(job) not in (2, 3):
            raise ValueError(f"jobs[{k}] must be (uav, sbs) or (uav, sbs, antennas)")
        antennas = as_antennas(job[2]) if len(job) == 3 else None
        prepared.append((as_float_array(f"jobs[{k}].uav", job[0]), as_float_array(f"jobs[{k}].sbs", job[1]), antennas))
    if method == "quadrature":
        out = _core.outage_quadrature_jobs(scenario.core, prepared, geometry, rtol, atol)
        for k, d in enumerate(out):
            _warn_unconverged(d, f" of jobs[{k}]")
    else:
        out = _core.outage_jobs(scenario.core, prepared, samples, seed, geometry)
    return [_result(d, scenario, seed, geometry, method) for d in out]


def fluctuation_samples(scenario: Scenario, samples: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """The fluctuation draws ``(theta_x, theta_y)`` (radians) that ``outage`` uses for ``seed``."""
    samples = as_count("samples", samples, 1, _core.MAX_SAMPLES)
    seed = as_count("seed", seed, 0, 2**63 - 1)
    return _core.fluctuation_samples(scenario.sigma_theta_rad, samples, seed)


def random_topology(scenario: Scenario, m: int, seed: int) -> np.ndarray:
    """``m`` SBS positions uniform in the area, from ``seed`` (numpy PCG64)."""
    m = as_count("m", m, 1, scenario.m_u)
    rng = np.random.default_rng(seed)
    return rng.uniform(0.0, scenario.area_m, size=(m, 2))
