"""Type stubs of the Rust extension ``thzcore._core`` (hand-written; keep in step with rust/python/mod.rs).

Arrays are float64 numpy arrays; positions in metres, angles in radians unless a
name says ``_deg``. Every function raises ``ValueError`` for bad values (naming
the argument and the allowed range; also for work that needs more memory than
``memory_limit()``), ``TypeError`` for wrong types and ``MemoryError`` when an
allocation within the limit fails. Long calls raise ``KeyboardInterrupt`` on Ctrl-C.
"""

from typing import Optional, Sequence

import numpy as np
import numpy.typing as npt

F64 = npt.NDArray[np.float64]

CHUNK: int
MAX_SAMPLES: int
MAX_ELEMENTS: int
MAX_ANTENNAS: int
MEMORY_LIMIT_VARIABLE: str

def memory_limit() -> int: ...
def check_memory(field: str, value: str, nbytes: float) -> None: ...

class CoreScenario:
    def __init__(
        self,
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
        nlos_loss_db: Optional[float],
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
    ) -> None: ...
    @property
    def noise_power_w(self) -> float: ...
    @property
    def wavelength_m(self) -> float: ...

def g0(n: int) -> float: ...
def g0_quadrature(n: int, rtol: float = 1e-12) -> tuple[float, float]: ...
def array_gain(n: int, psi_x: F64, psi_y: F64) -> F64: ...
def spatial_angles(uav: F64, sbs: F64) -> dict[str, F64]: ...
def link_budget(
    scenario: CoreScenario, uav: F64, sbs: F64, antennas: Optional[Sequence[int]] = None
) -> dict[str, F64]: ...
def sinr(
    scenario: CoreScenario,
    uav: F64,
    sbs: F64,
    theta_x: F64,
    theta_y: F64,
    geometry: str = "exact3d",
    los: bool = True,
    antennas: Optional[Sequence[int]] = None,
) -> F64: ...
def outage(
    scenario: CoreScenario,
    uav: F64,
    sbs: F64,
    samples: int,
    seed: int,
    geometry: str = "exact3d",
    antennas: Optional[Sequence[int]] = None,
) -> dict[str, object]: ...
def outage_positions(
    scenario: CoreScenario,
    uavs: F64,
    sbs: F64,
    samples: int,
    seed: int,
    geometry: str = "exact3d",
    antennas: Optional[Sequence[int]] = None,
) -> dict[str, object]: ...
def outage_jobs(
    scenario: CoreScenario,
    jobs: Sequence[tuple[F64, F64, Optional[Sequence[int]]]],
    samples: int,
    seed: int,
    geometry: str = "exact3d",
) -> list[dict[str, object]]: ...
def fluctuation_samples(sigma_rad: float, samples: int, seed: int) -> tuple[F64, F64]: ...

QUAD_MAX_LEVELS: int
QUAD_MIN_ATOL: float
QUAD_MAX_TOL: float

def outage_quadrature(
    scenario: CoreScenario,
    uav: F64,
    sbs: F64,
    geometry: str = "exact3d",
    antennas: Optional[Sequence[int]] = None,
    rtol: float = 1e-3,
    atol: float = 1e-12,
    max_levels: Optional[int] = None,
) -> dict[str, object]: ...
def outage_quadrature_jobs(
    scenario: CoreScenario,
    jobs: Sequence[tuple[F64, F64, Optional[Sequence[int]]]],
    geometry: str = "exact3d",
    rtol: float = 1e-3,
    atol: float = 1e-12,
    max_levels: Optional[int] = None,
) -> list[dict[str, object]]: ...
