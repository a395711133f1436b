//! The binary's error: one line that names the file, the array and what was expected.

use std::path::{Path, PathBuf};

use lantern_model::ModelError;

#[derive(Debug, thiserror::Error)]
pub enum CliError {
    #[error(transparent)]
    Model(#[from] ModelError),
    #[error(transparent)]
    Calib(#[from] lantern_calib::CalibError),
    #[error(transparent)]
    Loop(#[from] lantern_loop::LoopError),
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}: could not draw the plot: {message}")]
    Plot { path: PathBuf, message: String },
    #[error("{0}")]
    Usage(String),
}

impl CliError {
    /// An I/O error on `path`.
    pub fn io(path: &Path, source: std::io::Error) -> Self {
        Self::Io {
            path: path.to_path_buf(),
            source,
        }
    }
}
