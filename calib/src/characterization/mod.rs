//! Characterization (the paper's section 3.4): the complex propagation matrix `A` `[N x N]`
//! between the fitting basis and the ports' amplitudes, from intensity-only probes
//! `y_jp = |sum_k A_pk f_jk|^2`, up to one unobservable phase per port (rows are returned with
//! element 0 real and non-negative, the paper's `Phi_p0 = 0`).
//!
//! Rows are independent. Three starting solvers ([`Method`]) and a maximum-likelihood refinement
//! of each row on all probes ([`refine`]), on by default; the uncertainty of `A` is the
//! Gauss-Newton covariance of each row at the returned solution.

mod cone;
mod cross_terms;
mod lifted;
mod probes;
mod refine;
pub mod study;
pub mod synthetic;

use lantern_model::C64;
use rayon::prelude::*;

use crate::error::{CalibError, Result};
pub use probes::ProbeSet;

/// The solver that gives the starting `A`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Method {
    /// The paper's: `|A|` from the basis probes, least-squares cosines and sines of the phase
    /// differences, phases from the pairs with element 0.
    Paper,
    /// The paper's least squares with the `(cos, sin)` pairs in the unit disk and a Tikhonov term.
    Cone,
    /// Per port, the PSD-constrained least-squares fit of the lifted `conj(a) a^T`.
    Lifted,
}

impl Method {
    /// Every method, in the order of the study.
    pub const ALL: [Method; 3] = [Method::Paper, Method::Cone, Method::Lifted];

    /// The name the CLI takes.
    pub fn name(self) -> &'static str {
        match self {
            Method::Paper => "paper",
            Method::Cone => "cone",
            Method::Lifted => "lifted",
        }
    }
}

impl std::str::FromStr for Method {
    type Err = String;

    fn from_str(s: &str) -> std::result::Result<Self, String> {
        Method::ALL
            .into_iter()
            .find(|m| m.name() == s)
            .ok_or_else(|| format!("unknown characterization method `{s}` (expected paper, cone or lifted)"))
    }
}

/// How to solve.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SolveOptions {
    pub method: Method,
    /// Levenberg-Marquardt refinement of every row on all probes.
    pub refine: bool,
}

impl Default for SolveOptions {
    /// `lifted` then refinement: the most accurate in the study (README), and the start that
    /// needs no basis probes.
    fn default() -> Self {
        Self {
            method: Method::Lifted,
            refine: true,
        }
    }
}

/// A fitted propagation matrix with its uncertainty.
#[derive(Debug, Clone)]
pub struct Characterization {
    pub n: usize,
    /// `A` `[N x N]`, row-major, each row's element 0 real and non-negative.
    pub propagation: Vec<C64>,
    /// Standard deviation of each element of `A`, `sqrt(var Re + var Im)`, from the residuals.
    pub sigma: Vec<f64>,
    /// RMS intensity residual of each port.
    pub residual_rms: Vec<f64>,
    pub options: SolveOptions,
}

/// Fits `A` to the probes. `origin` names the data in errors.
pub fn characterize(origin: &str, probes: &ProbeSet, options: SolveOptions) -> Result<Characterization> {
    let n = probes.n();
    let start = match options.method {
        Method::Paper => cross_terms::CrossTermSystem::new(origin, probes)?.solve_rows(),
        Method::Cone => cone::solve_rows(&cross_terms::CrossTermSystem::new(origin, probes)?)?,
        Method::Lifted => lifted::LiftedSystem::new(origin, probes)?.solve_rows(options.refine),
    };
    let fits: Vec<refine::RowFit> = start
        .par_iter()
        .enumerate()
        .map(|(p, row)| refine::refine_row(row, probes.fields(), &probes.port(p), options.refine))
        .collect();
    if let Some(p) = fits
        .iter()
        .position(|f| f.row.iter().any(|z| !(z.re.is_finite() && z.im.is_finite())))
    {
        return Err(CalibError::Solver(format!(
            "{origin}: the {} solver gave a non-finite row {p}",
            options.method.name()
        )));
    }
    let mut propagation = Vec::with_capacity(n * n);
    let mut sigma = Vec::with_capacity(n * n);
    let mut residual_rms = Vec::with_capacity(n);
    for fit in fits {
        propagation.extend(gauge_row(&fit.row));
        sigma.extend(fit.sigma);
        residual_rms.push(fit.residual_rms);
    }
    Ok(Characterization {
        n,
        propagation,
        sigma,
        residual_rms,
        options,
    })
}

/// The row with its element 0 made real and non-negative (the unobservable row phase fixed).
fn gauge_row(row: &[C64]) -> Vec<C64> {
    let phase = C64::from_polar(1.0, -row[0].arg());
    row.iter().map(|z| z * phase).collect()
}

/// Relative Frobenius distance `||A - B D|| / ||B||` after the best phase `D_pp` for each row.
pub fn row_aligned_error(estimate: &[C64], truth: &[C64], n: usize) -> f64 {
    let mut distance = 0.0;
    for (e, t) in estimate.chunks_exact(n).zip(truth.chunks_exact(n)) {
        let overlap: C64 = e.iter().zip(t).map(|(e, t)| e.conj() * t).sum();
        let phase = if overlap.norm() > 0.0 {
            overlap / overlap.norm()
        } else {
            C64::new(1.0, 0.0)
        };
        distance += e.iter().zip(t).map(|(e, t)| (e * phase - t).norm_sqr()).sum::<f64>();
    }
    let norm: f64 = truth.iter().map(|z| z.norm_sqr()).sum();
    (distance / norm).sqrt()
}
