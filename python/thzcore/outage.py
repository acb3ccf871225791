"""Outage probability of every link (docs/model.md#outage-and-reward): the user-facing estimator API."""

from __future__ import annotations

import dataclasses
import math
import warnings
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
import numpy.typing as npt

from . import _core
from ._arrays import FloatArray, as_antennas, as_float_array
from ._checks import check_int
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
DEFAULT_RTOL: float = _core.QUAD_DEFAULT_RTOL
"""Default relative tolerance of ``method="quadrature"`` on every conditional outage (the core's)."""
DEFAULT_ATOL: float = _core.QUAD_DEFAULT_ATOL
"""Default absolute tolerance of ``method="quadrature"`` on every conditional outage (the core's)."""

P_FLOOR = 1e-6
"""Outage floor of the reward ``-ln(max(P_out, P_FLOOR))`` and of log-scale outage
plots (docs/model.md#outage-and-reward)."""
REWARD_METHOD: Method = "quadrature"
"""The estimator of the environments' reward: the deterministic quadrature; ``"mc"``
with ``REWARD_SAMPLES`` draws is the alternative."""
REWARD_QUADRATURE_RTOL = 1e-2
"""Relative tolerance of the reward's quadrature on each conditional outage. Measured
on 200 random 6-SBS positions (``benches/bench_quadrature_cost.py``'s, in one run at load
5.8): 0.51 ms a call against 0.85 ms at the core's default 1e-3 and 0.50 ms for the
4096-draw Monte Carlo (median error 0.7 %, up to 4 %), with actual errors of the network
outage below 2e-6 relative against a rtol 1e-6 run."""
REWARD_SAMPLES = 4096
"""Monte Carlo draws per reward with ``method="mc"``: one chunk of the core (stderr
about 0.005 at P_out = 0.1)."""


def reward_of(p_out_max: float) -> float:
    """The reward ``-ln(max(P_out, P_FLOOR))``, in [0, 13.8] (docs/model.md#outage-and-reward)."""
    return -math.log(max(float(p_out_max), P_FLOOR))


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
    estimate of ``per_link`` (of the angular rule, from level differences or
    adaptive leaf estimates, plus the Rayleigh tail beyond the radial cut-offs),
    a bound on the actual error rather than a one-sigma figure."""
    p_los: FloatArray
    """LoS probability of every link."""
    outage_given_los: FloatArray
    """Pr[gamma_i < gamma_th | LoS]."""
    samples: int
    """Monte Carlo: fluctuation draws. Quadrature: SINR evaluations over all
    refinement levels, in units of one fluctuation point for all links (each link
    is integrated on its own, so this is single-link evaluations / M_s)."""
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


def _tolerance(name: str, value: float | None, method: str) -> float | None:
    """A quadrature tolerance; ``None`` leaves the core's default. The core checks the range;
    a bool, which the bindings would read as 0 or 1, is refused here as the wrong type."""
    if value is None:
        return None
    if method != "quadrature":
        raise ValueError(f"{name} applies only to method='quadrature' (got method={method!r})")
    if isinstance(value, bool):
        raise TypeError(f"{name} must be a real number, got {value!r}")
    return value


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
        _warn_tolerance_missed(where, d["levels"], d["directions"], worst)


def _warn_tolerance_missed(where: str, levels: int, directions: int, worst: float) -> None:
    warnings.warn(
        f"quadrature outage{where} did not reach the tolerance by level {levels} "
        f"({directions} directions); error estimate {worst:.3g} is in stderr",
        RuntimeWarning,
        stacklevel=4,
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
    (``samples`` and ``seed`` are not used). Each link refines until its error
    estimate is within ``max(atol, rtol * q)`` for every conditional outage ``q``
    (LoS and, with ``nlos_loss_db``, NLoS); ``rtol`` in [0, 0.5] (default 1e-3),
    ``atol`` in [1e-15, 0.5] (default 1e-12). ``stderr`` then holds the error
    estimate; a ``RuntimeWarning`` says when the level cap or the work budget
    stopped it first.
    """
    _check_method(method)
    rtol, atol = _tolerance("rtol", rtol, method), _tolerance("atol", atol, method)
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
    _check_method(method)
    rtol, atol = _tolerance("rtol", rtol, method), _tolerance("atol", atol, method)
    ground = as_float_array("sbs", sbs)
    if ground.ndim != 2 or ground.shape[1] != 2 or ground.shape[0] == 0:
        # checked here too: with no positions (K = 0) no topology would check it
        raise ValueError(f"sbs has shape {ground.shape}, expected (M_s, 2) with M_s >= 1")
    if method == "quadrature":
        return _quadrature_many(scenario, uavs, ground, seed, geometry, antennas, rtol, atol)
    d = _core.outage_positions(
        scenario.core,
        as_float_array("uavs", uavs),
        ground,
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
    rtol: float | None,
    atol: float | None,
) -> OutageBatch:
    d = _core.outage_quadrature_positions(
        scenario.core,
        as_float_array("uavs", uavs),
        as_float_array("sbs", sbs),
        geometry,
        as_antennas(antennas),
        rtol,
        atol,
    )
    for k in np.flatnonzero(~d["converged"]):
        worst = float(max(np.max(d["error_given_los"][k]), np.max(d["error_given_nlos"][k])))
        _warn_tolerance_missed(f" at uavs[{k}]", int(d["levels"][k]), int(d["directions"][k]), worst)
    return OutageBatch(
        per_link=d["per_link"],
        stderr=d["stderr"],
        p_los=d["p_los"],
        outage_given_los=d["outage_given_los"],
        samples=int(d["samples"]),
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
    _check_method(method)
    rtol, atol = _tolerance("rtol", rtol, method), _tolerance("atol", atol, method)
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
    return _core.fluctuation_samples(scenario.sigma_theta_rad, samples, seed)


def random_topology(scenario: Scenario, m: int, seed: int) -> FloatArray:
    """``m`` SBS positions uniform in the area, from ``seed`` (numpy PCG64)."""
    count = check_int("m", m, 1, scenario.m_u)
    rng = np.random.default_rng(check_int("seed", seed, 0, _core.MAX_SEED))
    return rng.uniform(0.0, scenario.area_m, size=(count, 2))


def initial_topology(scenario: Scenario, rng: np.random.Generator) -> FloatArray:
    """The initial SBS set of the topology process (docs/model.md#network-dynamics): ``M_s``
    uniform in ``{m_s_min .. m_u}``, positions uniform in the area, drawn from ``rng``
    in that order (``thzcore.envs.TopologyProcess`` goes on drawing from the same ``rng``)."""
    n = int(rng.integers(scenario.m_s_min, scenario.m_u + 1))
    return rng.uniform(0.0, scenario.area_m, size=(n, 2))
