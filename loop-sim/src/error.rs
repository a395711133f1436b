//! Typed errors of the closed-loop crate: every failure names what was wrong and what was expected.

use lantern_calib::CalibError;
use lantern_model::ModelError;

/// Errors raised by `lantern-loop`.
#[derive(Debug, thiserror::Error)]
pub enum LoopError {
    /// Shapes, finiteness, parameters and files, as the model crate reports them.
    #[error(transparent)]
    Model(#[from] ModelError),
    /// Reconstructors fitted or trained by the calibration crate.
    #[error(transparent)]
    Calib(#[from] CalibError),
    /// A parameter outside its valid range: `what` names it (with its unit), `expected` the range.
    #[error("{origin}: {what} = {value} is invalid, expected {expected}")]
    Parameter {
        origin: String,
        what: String,
        value: String,
        expected: String,
    },
    /// A scenario file that does not parse or is inconsistent.
    #[error("{path}: {message}")]
    Scenario { path: std::path::PathBuf, message: String },
    /// Two parts of the loop that do not fit together (grids, mode sets, port counts).
    #[error("{origin}: {message}")]
    Mismatch { origin: String, message: String },
}

/// Result alias of the closed-loop crate.
pub type Result<T> = std::result::Result<T, LoopError>;

/// Refuses `what = value` unless it is finite and positive (`expected` says what it should be).
pub fn require_positive(origin: &str, what: &str, value: f64, expected: &str) -> Result<()> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(parameter_error(origin, what, value, expected))
    }
}

/// A [`LoopError::Parameter`] for `what = value` outside `expected`.
pub fn parameter_error(origin: &str, what: &str, value: impl std::fmt::Display, expected: &str) -> LoopError {
    LoopError::Parameter {
        origin: origin.into(),
        what: what.into(),
        value: value.to_string(),
        expected: expected.into(),
    }
}
