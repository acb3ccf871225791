"""thzcore: THz UAV fronthaul channel core, Gymnasium environments and TD3 training.

The physics is computed in Rust (``thzcore._core``); this package is the Python face.
"""

from importlib import metadata as _metadata

from .allocate import Allocation, allocate, allocate_jobs
from .channel import (
    GEOMETRIES,
    LinkBudget,
    SpatialAngles,
    array_gain,
    g0,
    g0_quadrature,
    link_budget,
    sinr,
    spatial_angles,
)
from .maps import AltitudeProfile, OutageMap, altitude_profile, outage_map
from .optimum import FlightProfile, OptimumResult, PointOutage, min_time_profile, optimum
from .outage import (
    OutageBatch,
    OutageResult,
    fluctuation_samples,
    outage,
    outage_jobs,
    outage_many,
    random_topology,
)
from .scenario import Scenario

__version__ = _metadata.version("thzcore")
"""The installed distribution's version (one source: Cargo.toml, via maturin)."""

__all__ = [
    "Allocation",
    "allocate",
    "allocate_jobs",
    "GEOMETRIES",
    "LinkBudget",
    "OutageBatch",
    "OutageResult",
    "Scenario",
    "SpatialAngles",
    "array_gain",
    "fluctuation_samples",
    "g0",
    "g0_quadrature",
    "link_budget",
    "outage",
    "outage_jobs",
    "outage_many",
    "random_topology",
    "sinr",
    "spatial_angles",
    "AltitudeProfile",
    "FlightProfile",
    "OptimumResult",
    "OutageMap",
    "PointOutage",
    "altitude_profile",
    "min_time_profile",
    "optimum",
    "outage_map",
]
