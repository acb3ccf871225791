"""Outage probability of every link (SPEC section 5): the user-facing estimator API."""

from __future__ import annotations

import dataclasses
from typing import Optional, Sequence

import numpy as np

from . import _core
from ._arrays import as_antennas, as_count, as_float_array
from .scenario import Scenario

DEFAULT_SAMPLES = 100_000
METHODS = ("mc",)


@dataclasses.dataclass(frozen=True)
class OutageResult:
    """Outage of one topology seen from one UAV position."""

    per_link: np.ndarray
    """P_out,i of every link (LoS mixed in analytically)."""
    stderr: np.ndarray
    """Standard error of ``per_link`` (0 when no draw was in outage: then the
    true value is below about 3 / samples)."""
    p_los: np.ndarray
    """LoS probability of every link."""
    outage_given_los: np.ndarray
    """Pr[gamma_i < gamma_th | LoS]."""
    samples: int
    seed: int
    geometry: str
    method: str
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
    def qos(self) -> bool:
        """Whether every link meets P_out,i < P_out,th."""
        return bool(np.all(self.per_link < self.p_out_th))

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
    if method not in METHODS:
        raise ValueError(f"method = {method!r} is out of range: allowed one of {', '.join(map(repr, METHODS))}")


def outage(
    scenario: Scenario,
    uav,
    sbs,
    samples: int = DEFAULT_SAMPLES,
    seed: int = 0,
    geometry: str = "exact3d",
    antennas: Optional[Sequence[int]] = None,
    method: str = "mc",
) -> OutageResult:
    """Outage probability of every link for a UAV at ``uav`` (3,) serving ``sbs`` (M_s, 2).

    Monte Carlo over the shared fluctuation (``samples`` draws from ``seed``),
    parallel in Rust with the GIL released; bit-identical for the same seed
    whatever the thread count, and the same draws at every position (common
    random numbers).
    """
    _check_method(method)
    samples = as_count("samples", samples, 1, _core.MAX_SAMPLES)
    seed = as_count("seed", seed, 0, 2**63 - 1)
    d = _core.outage(
        scenario.core,
        as_float_array("uav", uav),
        as_float_array("sbs", sbs),
        samples,
        seed,
        geometry,
        as_antennas(antennas),
    )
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
) -> OutageBatch:
    """Outage at many UAV positions ``uavs`` (K, 3) over one SBS set, in one parallel call,
    with the same fluctuation draws at every position."""
    samples = as_count("samples", samples, 1, _core.MAX_SAMPLES)
    seed = as_count("seed", seed, 0, 2**63 - 1)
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


def outage_jobs(
    scenario: Scenario,
    jobs: Sequence[tuple],
    samples: int = DEFAULT_SAMPLES,
    seed: int = 0,
    geometry: str = "exact3d",
) -> list[OutageResult]:
    """Outage of independent topologies in one parallel call.

    ``jobs``: a sequence of ``(uav, sbs)`` or ``(uav, sbs, antennas)`` tuples.
    """
    samples = as_count("samples", samples, 1, _core.MAX_SAMPLES)
    seed = as_count("seed", seed, 0, 2**63 - 1)
    prepared = []
    for k, job in enumerate(jobs):
        if len(job) not in (2, 3):
            raise ValueError(f"jobs[{k}] must be (uav, sbs) or (uav, sbs, antennas)")
        antennas = as_antennas(job[2]) if len(job) == 3 else None
        prepared.append(
            (as_float_array(f"jobs[{k}].uav", job[0]), as_float_array(f"jobs[{k}].sbs", job[1]), antennas)
        )
    out = _core.outage_jobs(scenario.core, prepared, samples, seed, geometry)
    return [
        OutageResult(
            per_link=d["per_link"],
            stderr=d["stderr"],
            p_los=d["p_los"],
            outage_given_los=d["outage_given_los"],
            samples=d["samples"],
            seed=seed,
            geometry=geometry,
            method="mc",
            p_out_th=scenario.p_out_th,
        )
        for d in out
    ]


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
