"""Antenna patterns, spatial angles, link budgets and SINR: thin wrappers over the core."""

from __future__ import annotations

import dataclasses
from typing import Literal

import numpy as np
import numpy.typing as npt

from . import _core
from ._arrays import FloatArray, as_antennas, as_float_array
from .scenario import Scenario

Geometry = Literal["exact3d", "paper"]
"""The name of a geometry model."""
GEOMETRIES: tuple[Geometry, ...] = _core.GEOMETRIES
"""Geometry models of the channel, the default first (docs/model.md#geometry)."""
DEFAULT_GEOMETRY: Geometry = GEOMETRIES[0]


def g0(n: int) -> float:
    """Normalisation G0(N) = 4 pi / integral of G_a over the sphere (exact lattice sum, cached)."""
    return _core.g0(n)


def g0_quadrature(n: int, rtol: float = 1e-12) -> tuple[float, float]:
    """G0(N) by adaptive quadrature over the sphere: ``(value, last relative refinement)``."""
    return _core.g0_quadrature(n, rtol)


def array_gain(n: int, psi_x: npt.ArrayLike, psi_y: npt.ArrayLike) -> FloatArray:
    """Normalised power pattern ``(D_N(psi_x) D_N(psi_y))^2`` in [0, 1], elementwise.

    ``psi`` are inter-element phases in radians (``k d sin(theta) cos(phi)`` ...);
    the inputs broadcast against each other.
    """
    x, y = np.broadcast_arrays(as_float_array("psi_x", psi_x), as_float_array("psi_y", psi_y))
    return _core.array_gain(n, np.ascontiguousarray(x), np.ascontiguousarray(y))


@dataclasses.dataclass(frozen=True)
class SpatialAngles:
    """Angles between links seen from the UAV (radians; rows i, columns j)."""

    theta_x: FloatArray
    """The paper's x-z plane angle theta_x_ij (docs/model.md#geometry)."""
    theta_y: FloatArray
    """The paper's y-z plane angle theta_y_ij (docs/model.md#geometry)."""
    separation: FloatArray
    """True 3-D angle between the directions to S_i and S_j."""
    elevation_deg: FloatArray
    """Elevation of the UAV seen from each SBS, degrees."""


def spatial_angles(uav: npt.ArrayLike, sbs: npt.ArrayLike) -> SpatialAngles:
    """Spatial angles of every SBS pair for a UAV at ``uav`` (3,) and SBSs ``sbs`` (M_s, 2)."""
    d = _core.spatial_angles(as_float_array("uav", uav), as_float_array("sbs", sbs))
    return SpatialAngles(**d)


@dataclasses.dataclass(frozen=True)
class LinkBudget:
    """Per-link budget without fluctuation, in LoS at boresight."""

    distance_m: FloatArray
    elevation_deg: FloatArray
    p_los: FloatArray
    path_gain: FloatArray
    """Power path gain (lambda / 4 pi L)^2 exp(-K L), linear."""
    rx_power_w: FloatArray
    """P_t G0(N_u) G0(N_s) g, W."""
    snr: FloatArray
    """rx_power_w / noise power, linear."""

    @property
    def snr_db(self) -> FloatArray:
        return np.asarray(10.0 * np.log10(self.snr), dtype=np.float64)


def link_budget(
    scenario: Scenario, uav: npt.ArrayLike, sbs: npt.ArrayLike, antennas: npt.ArrayLike | None = None
) -> LinkBudget:
    """Distances, elevations, P_LoS, path gains, received power and SNR of every link."""
    d = _core.link_budget(scenario.core, as_float_array("uav", uav), as_float_array("sbs", sbs), as_antennas(antennas))
    return LinkBudget(**d)


def sinr(
    scenario: Scenario,
    uav: npt.ArrayLike,
    sbs: npt.ArrayLike,
    theta_x: npt.ArrayLike,
    theta_y: npt.ArrayLike,
    geometry: Geometry = DEFAULT_GEOMETRY,
    los: bool = True,
    antennas: npt.ArrayLike | None = None,
) -> FloatArray:
    """SINR (linear) of every link for given fluctuation angles.

    ``theta_x``, ``theta_y``: 1-D arrays of fluctuation angles in radians (one
    sample each); returns ``(samples, M_s)``. ``los=True`` gives the LoS SINR,
    ``los=False`` the NLoS one (zero when NLoS is blocked).
    """
    tx = np.atleast_1d(as_float_array("theta_x", theta_x))
    ty = np.atleast_1d(as_float_array("theta_y", theta_y))
    return _core.sinr(
        scenario.core,
        as_float_array("uav", uav),
        as_float_array("sbs", sbs),
        tx,
        ty,
        geometry,
        bool(los),
        as_antennas(antennas),
    )
