//! Typed errors of the design crate: each names the parameter, file or figure that was wrong.

use std::path::PathBuf;

use lantern_model::ModelError;

/// Errors raised by `lantern-design`.
#[derive(Debug, thiserror::Error)]
pub enum DesignError {
    #[error(transparent)]
    Model(#[from] ModelError),
    #[error(transparent)]
    Calib(#[from] lantern_calib::CalibError),
    /// A design or search parameter outside its range.
    #[error("{name} = {value}: expected {expected}")]
    Parameter { name: String, value: f64, expected: String },
    /// A configuration file that does not parse or does not make sense.
    #[error("{origin}: {message}")]
    Config { origin: String, message: String },
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// The optimiser failed.
    #[error("optimiser: {0}")]
    Optimiser(String),
}

pub type Result<T> = std::result::Result<T, DesignError>;

impl DesignError {
    pub fn config(origin: &str, message: impl Into<String>) -> Self {
        Self::Config {
            origin: origin.into(),
            message: message.into(),
        }
    }

    pub fn io(path: &std::path::Path, source: std::io::Error) -> Self {
        Self::Io {
            path: path.to_path_buf(),
            source,
        }
    }
}
