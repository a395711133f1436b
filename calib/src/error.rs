//! Typed errors of the calibration crate: every failure names what was wrong and what was expected.

use lantern_model::ModelError;

/// Errors raised by `lantern-calib`.
#[derive(Debug, thiserror::Error)]
pub enum CalibError {
    /// Shapes, dtypes, finiteness, parameters and files, as the model crate reports them.
    #[error(transparent)]
    Model(#[from] ModelError),
    /// Fewer probes than a solver's unknowns for one port.
    #[error("{origin}: {probes} probes for {elements} fitting-basis elements, {why} needs at least {needed}")]
    TooFewProbes {
        origin: String,
        probes: usize,
        elements: usize,
        needed: usize,
        /// What needs them.
        why: String,
    },
    /// The probes do not determine the unknowns (their design matrix is rank deficient).
    #[error(
        "{origin}: {what} is rank deficient (smallest/largest eigenvalue {ratio:.1e}); probe with more diverse fields"
    )]
    RankDeficient { origin: String, what: String, ratio: f64 },
    /// The `paper` solver needs one probe per fitting-basis element.
    #[error(
        "{origin}: no basis probe (a field along basis element {element} alone) for the `paper` solver; use `lifted` or `cone`"
    )]
    MissingBasisProbe { origin: String, element: usize },
    /// The model has fewer modes than the fitting basis needs (Noll 2..N, `N - 1` modes).
    #[error(
        "{origin}: the model has {modes} modes, the fitting basis of {ports} ports needs N - 1 = {needed} (Noll 2..{ports}; `lantern model build --modes {needed}`)"
    )]
    TooFewModes {
        origin: String,
        modes: usize,
        ports: usize,
        needed: usize,
    },
    /// A FITS file that this reader refuses.
    #[error("{path}: {message}")]
    Fits { path: std::path::PathBuf, message: String },
    /// Camera frames in which the ports cannot be measured.
    #[error("{origin}: {message}")]
    Photometry { origin: String, message: String },
    /// A numerical solver failed.
    #[error("{0}")]
    Solver(String),
}

/// Result alias of the calibration crate.
pub type Result<T> = std::result::Result<T, CalibError>;
