//! Typed errors of the model crate: every failure names what was wrong and what was expected.

use std::path::PathBuf;

/// Errors raised by `lantern-model`.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    /// A file could not be opened, read or written.
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// An array is missing from an `.npz` archive.
    #[error("{path}: array `{array}` is missing (expected {expected})")]
    MissingArray {
        path: PathBuf,
        array: String,
        expected: String,
    },
    /// An array has the wrong dtype.
    #[error("{path}: array `{array}` has dtype {found}, expected {expected}")]
    DType {
        path: PathBuf,
        array: String,
        found: String,
        expected: String,
    },
    /// An array (from a file or from a caller) has the wrong shape.
    #[error("{origin}: array `{array}` has shape {found:?}, expected {expected}")]
    Shape {
        origin: String,
        array: String,
        found: Vec<usize>,
        expected: String,
    },
    /// An array holds NaN or infinite values.
    #[error("{origin}: array `{array}` holds a non-finite value at flat index {index}")]
    NonFinite {
        origin: String,
        array: String,
        index: usize,
    },
    /// An array whose values cannot describe what it holds (a pupil that transmits nothing, ...).
    #[error("{origin}: array `{array}` {problem}")]
    Values {
        origin: String,
        array: String,
        problem: String,
    },
    /// A scalar parameter is out of its physical range.
    #[error("parameter `{name}` = {value} is out of range: {expected}")]
    Parameter {
        name: &'static str,
        value: f64,
        expected: String,
    },
    /// A physical set-up that cannot work (no guided mode, too few modes, singular basis ...).
    #[error("{0}")]
    Physics(String),
}

/// Result alias of the model crate.
pub type Result<T> = std::result::Result<T, ModelError>;

impl ModelError {
    /// An error raised by a constructor, told where its arrays came from (a file read into it):
    /// a shape or finiteness error gets the origin as its own, any other error the origin before
    /// its message (unless the message names it already).
    pub fn with_origin(self, origin: &str) -> Self {
        match self {
            ModelError::Shape {
                array, found, expected, ..
            } => ModelError::Shape {
                origin: origin.into(),
                array,
                found,
                expected,
            },
            ModelError::NonFinite { array, index, .. } => ModelError::NonFinite {
                origin: origin.into(),
                array,
                index,
            },
            other => {
                let message = other.to_string();
                if message.contains(origin) {
                    other
                } else {
                    ModelError::Physics(format!("{origin}: {message}"))
                }
            }
        }
    }
}

/// Checks a positive, finite scalar parameter.
pub fn require_positive(name: &'static str, value: f64) -> Result<f64> {
    if value.is_finite() && value > 0.0 {
        Ok(value)
    } else {
        Err(ModelError::Parameter {
            name,
            value,
            expected: "a finite number > 0".into(),
        })
    }
}

/// Returns the first non-finite entry of `values`, as a [`ModelError::NonFinite`].
pub fn require_finite(origin: &str, array: &str, values: &[f64]) -> Result<()> {
    match values.iter().position(|v| !v.is_finite()) {
        None => Ok(()),
        Some(index) => Err(ModelError::NonFinite {
            origin: origin.into(),
            array: array.into(),
            index,
        }),
    }
}
