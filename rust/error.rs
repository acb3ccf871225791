//! The one error type of the core. Every variant says what was wrong and, where
//! it applies, which field and what range is allowed, so the bindings can turn it
//! into a Python `ValueError` without losing information.

use thiserror::Error;

#[derive(Debug, Clone, PartialEq, Error)]
pub enum CoreError {
    /// A scalar parameter outside its allowed range (or not finite).
    #[error("{field} = {value} is out of range: allowed {allowed}")]
    OutOfRange { field: String, value: String, allowed: String },
    /// An array with the wrong number of rows, columns or entries.
    #[error("{field} has shape {got}, expected {expected}")]
    Shape { field: String, got: String, expected: String },
    /// NaN or infinity where a finite number is required.
    #[error("{field} contains a non-finite value ({value}); every entry must be finite")]
    NonFinite { field: String, value: String },
    /// The inputs are individually valid but describe an impossible situation.
    #[error("{0}")]
    Invalid(String),
    /// The work a parameter asks for needs more memory than the limit allows
    /// (`crate::memory`); refused before anything is allocated.
    #[error("{field} = {value} is out of range: it needs about {requested} of memory, more than the limit of {limit}")]
    TooLarge { field: String, value: String, requested: String, limit: String },
    /// An allocation within the limit failed: the machine has less free memory than asked.
    #[error("{field}: could not allocate {requested}")]
    OutOfMemory { field: String, requested: String },
    /// The computation was stopped through its `Cancel` token.
    #[error("cancelled")]
    Cancelled,
}

pub type Result<T> = std::result::Result<T, CoreError>;

impl CoreError {
    pub fn out_of_range(field: &str, value: impl std::fmt::Display, allowed: &str) -> Self {
        CoreError::OutOfRange { field: field.to_string(), value: value.to_string(), allowed: allowed.to_string() }
    }

    pub fn shape(field: &str, got: impl std::fmt::Display, expected: &str) -> Self {
        CoreError::Shape { field: field.to_string(), got: got.to_string(), expected: expected.to_string() }
    }
}

/// Fails with `NonFinite` unless every value is finite.
pub fn ensure_finite(field: &str, values: &[f64]) -> Result<()> {
    match values.iter().find(|v| !v.is_finite()) {
        Some(v) => Err(CoreError::NonFinite { field: field.to_string(), value: v.to_string() }),
        None => Ok(()),
    }
}
