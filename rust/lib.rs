//! thzcore: the THz UAV fronthaul channel in plain Rust.
//!
//! The math modules take and return plain Rust values; only `python` (behind the
//! `python` cargo feature) knows about Python.

pub mod allocate;
pub mod antenna;
pub mod cancel;
pub mod channel;
pub mod error;
pub mod geometry;
pub mod hover_decision;
pub mod hover_value;
pub mod mc_amplitude;
pub mod memory;
pub mod motion;
pub mod outage;
pub mod pool;
pub mod quadrature;
pub mod region;
pub mod scenario;
mod simd;
pub mod trig;

#[cfg(feature = "python")]
mod python;

pub use allocate::{allocate, allocate_batch, Allocation, AllocationOptions, StopReason, WarmStart};
pub use antenna::{g0, g0_quadrature, power_pattern};
pub use cancel::Cancel;
pub use channel::{LinkBudget, LinkSet};
pub use error::{CoreError, Result};
pub use geometry::Topology;
pub use outage::{outage, outage_batch, Job, McOptions, OutageEstimate};
pub use quadrature::{
    outage_quadrature, outage_quadrature_batch, outage_quadrature_positions, QuadratureEstimate, QuadratureOptions,
};
pub use scenario::{Geometry, Scenario};
