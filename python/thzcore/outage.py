"""Outage probability of every link (SPEC section 5): the user-facing estimator API."""

from __future__ import annotations

import dataclasses
import math
import warnings
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
import numpy.typing as npt

from . import _core
from ._arrays import FloatArray, as_antennas, as_count, as_float_array
from .channel import DEFAULT_GEOMETRY, Geometry
from .scenario import Scenario

if TYPE_CHECKING:
    from ._core import _Estimate, _QuadratureEstimate

Method = Literal["mc", "quadrature"]
"""The name of an outage estimator."""
Job = tuple[npt.ArrayLike, npt.ArrayLike] | tuple[npt.ArrayLike, npt.ArrayLike, npt.ArrayLike | None]
"""One independent topology: ``(uav, sbs)`` or ``(uav, sbs, antennas)``."""

DEFAULT_SAMPLES = 100_000
METHODS: tuple[Method, ...] = ("mc", "quadrature")
"""Outage estimators: ``"mc"`` (Monte Carlo, the default) and ``"quadrature"``
(deterministic polar quadrature, ``rust/quadrature.rs``)."""
DEFAULT_METHOD: Method = "mc"
DEFAULT_RTOL = 1e-3
"""Default relative tolerance of ``method="quadrature"`` on every conditional outage."""
DEFAULT_ATOL = 1e-12
"""Default absolute tolerance of ``method="quadrature"`` on every conditional outage."""


class PerLinkSummary:
    """Network-level views of a result with ``per_link`` and ``stderr`` arrays
    (and ``p_out_th`` for ``qos``)."""

    per_link: FloatArray
    stderr: FloatArray
    p_out_th: float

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

    per_link: FloatArray
    """P_out,i of every link (LoS mixed in analytically)."""
    stderr: FloatArray
    """Monte Carlo: standard error of ``per_link`` (0 when no draw was in outage:
    then the true value is below about 3 / samples). Quadrature: the error
    estimate of ``per_link`` (difference of the last two refinement levels plus
    the truncated Rayleigh tail)."""
    p_los: FloatArray
    """LoS probability of every link."""
    outage_given_los: FloatArray
    """Pr[gamma_i < gamma_th | LoS]."""
    samples: int
    """Monte Carlo: fluctuation draws. Quadrature: SINR evaluations (fluctuation
    points, all links at once) over all refinement levels."""
    seed: int
    """The seed passed (quadrature draws nothing and ignores it)."""
    geometry: Geometry
    method: Method
    p_out_th: float

    def to_dict(self) -> dict[str, Any]:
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


def _check_method(method: object) -> None:
    if not isinstance(method, str):
        raise TypeError(f"method must be a string, got {method!r}")
    if method not in METHODS:
        raise ValueError(f"method = {method!r} is out of range: allowed one of {', '.join(map(repr, METHODS))}")


def _tolerance(name: str, value: Any, default: float, method: str, low: float) -> float:
    """A quadrature tolerance: ``None`` means the default; only ``method="quadrature"`` takes one."""
    if value is None:
        return default
    if method != "quadrature":
        raise ValueError(f"{name} applies only to method='quadrature' (got method={method!r})")
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise TypeError(f"{name} must be a real number, got {value!r}")
    tol = float(value)
    high = _core.QUAD_MAX_TOL
    if not (math.isfinite(tol) and low <= tol <= high):
        raise ValueError(f"{name} = {tol} is out of range: allowed [{low:g}, {high:g}]")
    return tol


def _tolerances(method: str, rtol: Any, atol: Any) -> tuple[float, float]:
    return (
        _tolerance("rtol", rtol, DEFAULT_RTOL, method, 0.0),
        _tolerance("atol", atol, DEFAULT_ATOL, method, _core.QUAD_MIN_ATOL),
    )


def _checked(method: str, samples: Any, seed: Any, rtol: Any, atol: Any) -> tuple[int, int, float, float]:
    """The estimator settings every entry point takes, validated."""
    _check_method(method)
    n = as_count("samples", samples, 1, _core.MAX_SAMPLES)
    s = as_count("seed", seed, 0, 2**63 - 1)
    return (n, s, *_tolerances(method, rtol, atol))


def _result(d: _Estimate, scenario: Scenario, seed: int, geometry: Geometry, method: Method) -> OutageResult:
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


def _warn_unconverged(d: _QuadratureEstimate, where: str = "") -> None:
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
    uav: npt.ArrayLike,
    sbs: npt.ArrayLike,
    samples: int = DEFAULT_SAMPLES,
    seed: int = 0,
    geometry: Geometry = DEFAULT_GEOMETRY,
    antennas: npt.ArrayLike | None = None,
    method: Method = DEFAULT_METHOD,
    *,
    rtol: float | None = None,
    atol: float | None = None,
) -> OutageResult:
    """Outage probability of every link for a UAV at ``uav`` (3,) serving ``sbs`` (M_s, 2).

    ``method="mc"``: Monte Carlo over the shared fluctuation (``samples`` draws
    from ``seed``), parallel in Rust with the GIL released; bit-identical for the
    same seed whatever the thread count, and the same draws at every position
    (common random numbers).

    ``method="quadrature"``: deterministic polar quadrature over the fluctuation
    (``samples`` and ``seed`` are not used). It refines until two levels agree
    within ``max(atol, rtol * q)`` for every conditional outage ``q`` (LoS and,
    with ``nlos_loss_db``, NLoS); ``rtol`` in [0, 0.5] (default 1e-3), ``atol``
    in [1e-15, 0.5] (default 1e-12). ``stderr`` then holds the error estimate;
    a ``RuntimeWarning`` says when the level cap stopped it first.
    """
    samples, seed, rtol, atol = _checked(method, samples, seed, rtol, atol)
    core, u, s, a = scenario.core, as_float_array("uav", uav), as_float_array("sbs", sbs), as_antennas(antennas)
    if method == "quadrature":
        q = _core.outage_quadrature(core, u, s, geometry, a, rtol, atol)
        _warn_unconverged(q)
        return _result(q, scenario, seed, geometry, method)
    return _result(_core.outage(core, u, s, samples, seed, geometry, a), scenario, seed, geometry, method)


@dataclasses.dataclass(frozen=True)
class OutageBatch:
    """Outage at K UAV positions over one SBS set: arrays of shape (K, M_s)."""

    per_link: FloatArray
    stderr: FloatArray
    p_los: FloatArray
    outage_given_los: FloatArray
    samples: int
    seed: int
    geometry: Geometry
    method: Method = DEFAULT_METHOD

    @property
    def max(self) -> FloatArray:
        """Network outage at each position, (K,)."""
        return np.asarray(np.max(self.per_link, axis=1), dtype=np.float64)

    @property
    def max_stderr(self) -> FloatArray:
        """Standard error of the worst link at each position, (K,)."""
        worst = np.argmax(self.per_link, axis=1)[:, None]
        return np.asarray(np.take_along_axis(self.stderr, worst, axis=1)[:, 0], dtype=np.float64)


def outage_many(
    scenario: Scenario,
    uavs: npt.ArrayLike,
    sbs: npt.ArrayLike,
    samples: int = DEFAULT_SAMPLES,
    seed: int = 0,
    geometry: Geometry = DEFAULT_GEOMETRY,
    antennas: npt.ArrayLike | None = None,
    method: Method = DEFAULT_METHOD,
    *,
    rtol: float | None = None,
    atol: float | None = None,
) -> OutageBatch:
    """Outage at many UAV positions ``uavs`` (K, 3) over one SBS set, in one parallel call,
    with the same fluctuation draws at every position (``method="mc"``) or by
    quadrature, each position refined to ``rtol``/``atol`` (see ``outage``)."""
    samples, seed, rtol, atol = _checked(method, samples, seed, rtol, atol)
    if method == "quadrature":
        return _quadrature_many(scenario, uavs, sbs, seed, geometry, antennas, rtol, atol)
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


def _quadrature_many(
    scenario: Scenario,
    uavs: npt.ArrayLike,
    sbs: npt.ArrayLike,
    seed: int,
    geometry: Geometry,
    antennas: npt.ArrayLike | None,
    rtol: float,
    atol: float,
) -> OutageBatch:
    points = as_float_array("uavs", uavs)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"uavs has shape {points.shape}, expected (K, 3): x, y, z in m")
    ground = as_float_array("sbs", sbs)
    slots = as_antennas(antennas)
    out = _core.outage_quadrature_jobs(scenario.core, [(u, ground, slots) for u in points], geometry, rtol, atol)
    for k, d in enumerate(out):
        _warn_unconverged(d, f" at uavs[{k}]")
    m = ground.shape[0]

    def stack(key: Literal["per_link", "stderr", "p_los", "outage_given_los"]) -> FloatArray:
        return np.array([d[key] for d in out], dtype=np.float64).reshape(len(out), m)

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
    jobs: Sequence[Job],
    samples: int = DEFAULT_SAMPLES,
    seed: int = 0,
    geometry: Geometry = DEFAULT_GEOMETRY,
    method: Method = DEFAULT_METHOD,
    *,
    rtol: float | None = None,
    atol: float | None = None,
) -> list[OutageResult]:
    """Outage of independent topologies in one parallel call.

    ``jobs``: a sequence of ``(uav, sbs)`` or ``(uav, sbs, antennas)`` tuples.
    ``method``, ``rtol``, ``atol`` as for ``outage``.
    """
    samples, seed, rtol, atol = _checked(method, samples, seed, rtol, atol)
    prepared: list[_core._Job] = []
    for k, job in enumerate(jobs):
        if len(job) not in (2, 3):
            raise ValueError(f"jobs[{k}] must be (uav, sbs) or (uav, sbs, antennas)")
        antennas = as_antennas(job[2]) if len(job) == 3 else None
        prepared.append((as_float_array(f"jobs[{k}].uav", job[0]), as_float_array(f"jobs[{k}].sbs", job[1]), antennas))
    if method == "quadrature":
        quad = _core.outage_quadrature_jobs(scenario.core, prepared, geometry, rtol, atol)
        for k, q in enumerate(quad):
            _warn_unconverged(q, f" of jobs[{k}]")
        return [_result(q, scenario, seed, geometry, method) for q in quad]
    out = _core.outage_jobs(scenario.core, prepared, samples, seed, geometry)
    return [_result(d, scenario, seed, geometry, method) for d in out]


def fluctuation_samples(scenario: Scenario, samples: int, seed: int = 0) -> tuple[FloatArray, FloatArray]:
    """The fluctuation draws ``(theta_x, theta_y)`` (radians) that ``outage`` uses for ``seed``."""
    n = as_count("samples", samples, 1, _core.MAX_SAMPLES)
    s = as_count("seed", seed, 0, 2**63 - 1)
    return _core.fluctuation_samples(scenario.sigma_theta_rad, n, s)


def random_topology(scenario: Scenario, m: int, seed: int) -> FloatArray:
    """``m`` SBS positions uniform in the area, from ``seed`` (numpy PCG64)."""
    count = as_count("m", m, 1, scenario.m_u)
    rng = np.random.default_rng(seed)
    return rng.uniform(0.0, scenario.area_m, size=(count, 2))
