"""Type stubs of the Rust extension ``thzcore._core`` (hand-written; ``python -m mypy.stubtest
thzcore._core`` checks them against the built module, keep them in step with rust/python/mod.rs).

Arrays are float64 numpy arrays; positions in metres, angles in radians unless a
name says ``_deg``. Every function raises ``ValueError`` for bad values (naming
the argument and the allowed range; also for work that needs more memory than
``memory_limit()``), ``TypeError`` for wrong types and ``MemoryError`` when an
allocation within the limit fails. Long calls raise ``KeyboardInterrupt`` on Ctrl-C.
"""

from collections.abc import Sequence
from typing import Literal, TypedDict, final

import numpy as np
import numpy.typing as npt

_F64 = npt.NDArray[np.float64]
_Geometry = Literal["exact3d", "paper"]
_Job = tuple[_F64, _F64, Sequence[int] | None]

__all__ = [
    "CoreScenario",
    "HoverDecision",
    "HoverValue",
    "hover_candidates",
    "g0",
    "g0_quadrature",
    "array_gain",
    "spatial_angles",
    "link_budget",
    "sinr",
    "outage",
    "outage_positions",
    "outage_jobs",
    "fluctuation_samples",
    "outage_quadrature",
    "outage_quadrature_jobs",
    "outage_quadrature_positions",
    "QUAD_DEFAULT_RTOL",
    "QUAD_DEFAULT_ATOL",
    "QUAD_DEFAULT_MAX_LEVELS",
    "QUAD_MAX_LEVELS",
    "QUAD_MIN_ATOL",
    "QUAD_MAX_TOL",
    "CHUNK",
    "MAX_SAMPLES",
    "MAX_ELEMENTS",
    "MAX_ANTENNAS",
    "MAX_SEED",
    "GEOMETRIES",
    "SCENARIO_DEFAULTS",
    "MEMORY_LIMIT_VARIABLE",
    "memory_limit",
    "check_memory",
    "dot3_rows",
    "motion_steps",
    "env_evaluate",
    "allocate",
    "allocate_jobs",
    "ALLOC_DEFAULT_SIZE_MIN",
    "ALLOC_DEFAULT_SIZE_MAX",
    "ALLOC_DEFAULT_TOL",
    "ALLOC_DEFAULT_RTOL",
    "ALLOC_DEFAULT_MAX_EVALUATIONS",
    "ALLOC_MAX_EVALUATIONS",
]

CHUNK: int
"""Monte Carlo draws per chunk (one ChaCha8 stream each)."""
MAX_SAMPLES: int
"""Most Monte Carlo draws of one call."""
MAX_SEED: int
"""Largest seed (seeds are integers in [0, MAX_SEED])."""
MAX_ELEMENTS: int
"""Most elements per side of an array."""
MAX_ANTENNAS: int
"""Most UAV antennas (``m_u``)."""
QUAD_DEFAULT_RTOL: float
QUAD_DEFAULT_ATOL: float
QUAD_DEFAULT_MAX_LEVELS: int
QUAD_MAX_LEVELS: int
QUAD_MIN_ATOL: float
QUAD_MAX_TOL: float
GEOMETRIES: tuple[_Geometry, ...]
"""The geometry models, the default first."""
SCENARIO_DEFAULTS: dict[str, int | float | None]
"""The core's default scenario (per-antenna fields as one value for every antenna)."""
MEMORY_LIMIT_VARIABLE: str
"""The environment variable that sets the memory limit (``THZCORE_MAX_MEMORY``)."""

def memory_limit() -> int:
    """The memory one call may ask for, bytes (half the machine's, or THZCORE_MAX_MEMORY)."""

def check_memory(field: str, value: str, nbytes: float) -> None:
    """ValueError naming ``field = value`` and the limit when ``nbytes`` is above ``memory_limit()``."""

ALLOC_DEFAULT_SIZE_MIN: int
"""Smallest default UAV array size of the allocation (elements per side)."""
ALLOC_DEFAULT_SIZE_MAX: int
ALLOC_DEFAULT_TOL: float
"""Default optimality gap of the allocation search."""
ALLOC_DEFAULT_RTOL: float
"""Default quadrature tolerance of the allocation's objective."""
ALLOC_DEFAULT_MAX_EVALUATIONS: int
ALLOC_MAX_EVALUATIONS: int

@final
class CoreScenario:
    """A validated scenario, built once on the Python side and passed to every call."""

    def __new__(
        cls,
        *,
        n_uav: Sequence[int],
        n_sbs: Sequence[int],
        pt_w: Sequence[float],
        fc_hz: float,
        sigma_theta_deg: float,
        k_abs: float,
        bandwidth_hz: float,
        noise_figure_db: float,
        temperature_k: float,
        gamma_th_db: float,
        los_a: float,
        los_b: float,
        nlos_loss_db: float | None,
        p_out_th: float,
        area_m: float,
        h_min: float,
        h_max: float,
        v_max: float,
        a_max: float,
        dt: float,
        m_u: int,
        m_s_min: int,
        m_d_max: int,
        t_min: float,
        t_max: float,
    ) -> CoreScenario: ...
    @property
    def noise_power_w(self) -> float: ...
    @property
    def wavelength_m(self) -> float: ...

@final
class HoverValue:
    """The learned hover value's forward pass (``thzcore.hover_value``), built once from
    the weights: layers are ``(weight (out, in), bias (out,))``, pair layers take 4
    inputs, the first link layer 6 plus the last pair width, the last link layer 1 output."""

    def __new__(
        cls,
        *,
        log_c0: float,
        k_abs: float,
        los_a: float,
        los_b: float,
        n_uav: int,
        pair: Sequence[tuple[_F64, _F64]],
        link: Sequence[tuple[_F64, _F64]],
    ) -> HoverValue: ...
    def per_link(self, points: _F64, sbs: _F64) -> _F64:
        """Predicted ``log P_out,i`` (K, M) at ``points`` (K, 3) above the ground for ``sbs`` (M, 2), M >= 1."""
    def network(self, points: _F64, sbs: _F64) -> _F64:
        """Predicted ``log max_i P_out,i`` (K,): the max over the links of ``per_link``."""
    def best_candidate(
        self,
        sbs: _F64,
        extra: _F64,
        *,
        area_m: float,
        h_min: float,
        h_max: float,
        grid_xy: int,
        altitudes: Sequence[float],
        starts: int,
        steps_m: Sequence[float],
    ) -> _F64:
        """The decision (``thzcore.hover_value.best_candidate``): the candidate (3,) m with the
        lowest value among ``extra`` (n, 3) and the topology's candidates, after the polish."""

    def decision(
        self,
        sbs: _F64,
        extra: _F64,
        *,
        area_m: float,
        h_min: float,
        h_max: float,
        grid_xy: int,
        altitudes: Sequence[float],
        starts: int,
        steps_m: Sequence[float],
    ) -> HoverDecision:
        """The same decision one stage at a time (``thzcore.hover_value.decision``): nothing is
        scored until its first ``step``."""

@final
class HoverDecision:
    """A decision under the hover value run a stage at a time (``HoverValue.decision``)."""

    def step(self, points: int) -> _F64:
        """Scores at most ``points`` more points (>= 1; nothing once done), on through the
        stages; the best point (3,) m found so far."""
    def finish(self) -> _F64:
        """Scores the points left; the decision's answer (3,) m."""
    @property
    def stages(self) -> int:
        """Stages in all: the candidates, then one per polish half-width."""
    @property
    def stages_done(self) -> int: ...
    @property
    def points_scored(self) -> int: ...
    @property
    def done(self) -> bool: ...

def hover_candidates(
    sbs: _F64, *, area_m: float, h_min: float, h_max: float, grid_xy: int, altitudes: Sequence[float]
) -> _F64:
    """The decision's candidates without the caller's (``thzcore.hover_value.fixed_candidates``), (n, 3) m."""

class _SpatialAngles(TypedDict):
    theta_x: _F64
    theta_y: _F64
    separation: _F64
    elevation_deg: _F64

class _LinkBudget(TypedDict):
    distance_m: _F64
    elevation_deg: _F64
    p_los: _F64
    path_gain: _F64
    rx_power_w: _F64
    snr: _F64

class _Estimate(TypedDict):
    """Outage of one topology (``outage_positions``: arrays of shape (K, M_s))."""

    per_link: _F64
    stderr: _F64
    outage_given_los: _F64
    p_los: _F64
    samples: int

class _QuadratureEstimate(_Estimate):
    error_given_los: _F64
    outage_given_nlos: _F64
    error_given_nlos: _F64
    levels: int
    directions: int
    scan_step_rad: float
    r_max_rad: float
    converged: bool

class _QuadraturePositions(_Estimate):
    """``outage_quadrature_positions``: (K, M_s) arrays, (K,) ``converged``, ``levels``, ``directions``."""

    error_given_los: _F64
    outage_given_nlos: _F64
    error_given_nlos: _F64
    levels: npt.NDArray[np.uint32]
    directions: npt.NDArray[np.uint64]
    converged: npt.NDArray[np.bool_]

def g0(n: int) -> float: ...
def g0_quadrature(n: int, rtol: float = 1e-12) -> tuple[float, float]: ...
def array_gain(n: int, psi_x: _F64, psi_y: _F64) -> _F64: ...
def spatial_angles(uav: _F64, sbs: _F64) -> _SpatialAngles: ...
def link_budget(scenario: CoreScenario, uav: _F64, sbs: _F64, antennas: Sequence[int] | None = None) -> _LinkBudget: ...
def sinr(
    scenario: CoreScenario,
    uav: _F64,
    sbs: _F64,
    theta_x: _F64,
    theta_y: _F64,
    geometry: _Geometry = "exact3d",
    los: bool = True,
    antennas: Sequence[int] | None = None,
) -> _F64: ...
def outage(
    scenario: CoreScenario,
    uav: _F64,
    sbs: _F64,
    samples: int,
    seed: int,
    geometry: _Geometry = "exact3d",
    antennas: Sequence[int] | None = None,
) -> _Estimate: ...
def outage_positions(
    scenario: CoreScenario,
    uavs: _F64,
    sbs: _F64,
    samples: int,
    seed: int,
    geometry: _Geometry = "exact3d",
    antennas: Sequence[int] | None = None,
) -> _Estimate: ...
def outage_jobs(
    scenario: CoreScenario,
    jobs: Sequence[_Job],
    samples: int,
    seed: int,
    geometry: _Geometry = "exact3d",
) -> list[_Estimate]: ...
def fluctuation_samples(sigma_rad: float, samples: int, seed: int) -> tuple[_F64, _F64]: ...
def outage_quadrature(
    scenario: CoreScenario,
    uav: _F64,
    sbs: _F64,
    geometry: _Geometry = "exact3d",
    antennas: Sequence[int] | None = None,
    rtol: float | None = None,
    atol: float | None = None,
    max_levels: int | None = None,
) -> _QuadratureEstimate: ...
def outage_quadrature_jobs(
    scenario: CoreScenario,
    jobs: Sequence[_Job],
    geometry: _Geometry = "exact3d",
    rtol: float | None = None,
    atol: float | None = None,
    max_levels: int | None = None,
) -> list[_QuadratureEstimate]: ...
def outage_quadrature_positions(
    scenario: CoreScenario,
    uavs: _F64,
    sbs: _F64,
    geometry: _Geometry = "exact3d",
    antennas: Sequence[int] | None = None,
    rtol: float | None = None,
    atol: float | None = None,
    max_levels: int | None = None,
) -> _QuadraturePositions: ...

_B = npt.NDArray[np.bool_]

def dot3_rows(values: _F64, rounding: Literal["plain", "fused"]) -> _F64:
    """numpy's ``v.dot(v)`` of each row of ``values`` (K, 3) under ``rounding``."""

def motion_steps(
    scenario: CoreScenario,
    command: Literal["acceleration", "velocity"],
    positions: _F64,
    velocities: _F64,
    actions: _F64,
    rounding: Literal["plain", "fused"],
) -> tuple[_F64, _F64, _F64, _F64, _B, _B]:
    """One control step of N UAVs (``thzcore.actuation.actuate`` row by row): new positions,
    velocities, applied accelerations (N, 3), largest acceleration (N,), stopped and braked axes (N, 3)."""

def env_evaluate(
    scenario: CoreScenario,
    positions: _F64,
    velocities: _F64,
    targets: _F64 | None,
    slot_positions: _F64,
    active: _B,
    method: Literal["mc", "quadrature"],
    samples: int,
    seed: int,
    geometry: _Geometry,
    rtol: float | None,
) -> tuple[
    _F64,
    _F64,
    _F64,
    _F64,
    _F64,
    list[int],
    list[float],
    list[int],
    list[float],
    list[bool],
    list[tuple[int, int, int, float]],
]:
    """The outage of N full-variant env copies in one batched call, with the geometric part of
    their observations: ``(observation (N, size), per_link, stderr, p_los, outage_given_los
    (N, m_u) by slot, samples, worst, worst_slot, worst_stderr, qos (lists of N),
    unconverged [(copy, levels, directions, error)])``."""

class _Allocation(TypedDict):
    antennas: list[int]
    pt_w: _F64
    n_uav: list[int]
    p_max_w: _F64
    before: _QuadratureEstimate
    after: _QuadratureEstimate
    lower_bound: float | None
    power_lower_bound: float | None
    gap: float | None
    certified: bool
    stop: str
    evaluations: int
    link_evaluations: int
    unconverged_evaluations: int
    history: _F64
    jacobian: _F64
    isolated: _F64
    sizes: list[int]
    floor: _F64

def allocate(
    scenario: CoreScenario,
    uav: _F64,
    sbs: _F64,
    antennas: Sequence[int] | None = None,
    power: bool = True,
    size: bool = True,
    sizes: Sequence[int] | None = None,
    total_power_w: float | None = None,
    geometry: _Geometry = "exact3d",
    rtol: float | None = None,
    atol: float | None = None,
    max_levels: int | None = None,
    tol: float | None = None,
    max_evaluations: int | None = None,
    least_power: bool = True,
    start_pt_w: Sequence[float] | None = None,
    start_n_uav: Sequence[int] | None = None,
    start_jacobian: Sequence[float] | None = None,
    size_window: int | None = None,
) -> _Allocation: ...
def allocate_jobs(
    scenario: CoreScenario,
    jobs: Sequence[_Job],
    power: bool = True,
    size: bool = True,
    sizes: Sequence[int] | None = None,
    total_power_w: float | None = None,
    geometry: _Geometry = "exact3d",
    rtol: float | None = None,
    atol: float | None = None,
    max_levels: int | None = None,
    tol: float | None = None,
    max_evaluations: int | None = None,
    least_power: bool = True,
    starts: Sequence[tuple[Sequence[float] | None, Sequence[int] | None, Sequence[float] | None] | None] | None = None,
    size_window: int | None = None,
) -> list[_Allocation]: ...
