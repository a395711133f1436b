//! Characterization (the paper's section 3.4): the complex propagation matrix `A` `[N x K]`
//! from `K` fitting-basis elements to the `N` ports' amplitudes, from intensity-only probes
//! `y_jp = |sum_k A_pk f_jk|^2`, up to one unobservable phase per port (rows are returned with
//! element 0 real and non-negative, the paper's `Phi_p0 = 0`). The paper's basis has `K = N`; a
//! larger one (every guided mode of the entrance and more, [`crate::entrance_basis`]) represents a
//! bench lantern that the model's `N`-element basis cannot.
//!
//! Rows are independent. Three starting solvers ([`Method`]) and a maximum-likelihood refinement
//! of each row on all probes ([`refine`]), on by default, under the noise model the options give;
//! the uncertainty of `A` is the Gauss-Newton covariance of each row at the returned solution, in
//! the gauge of the returned rows ([`uncertainty`]).

mod cone;
mod cross_terms;
mod lifted;
mod noise_model;
mod probes;
mod refine;
pub mod study;
pub mod synthetic;
pub mod uncertainty;

use lantern_model::C64;
use rayon::prelude::*;

use crate::error::{CalibError, Result};
pub use noise_model::NoiseModel;
pub use probes::ProbeSet;
pub use uncertainty::RowUncertainty;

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
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SolveOptions {
    pub method: Method,
    /// Levenberg-Marquardt refinement of every row on all probes.
    pub refine: bool,
    /// The noise the refinement weights by (read noise alone: plain least squares).
    pub noise: NoiseModel,
}

impl Default for SolveOptions {
    /// `lifted` then refinement: the most accurate in the study (docs/characterization.md), and the start that
    /// needs no basis probes; read noise alone.
    fn default() -> Self {
        Self {
            method: Method::Lifted,
            refine: true,
            noise: NoiseModel::default(),
        }
    }
}

/// A fitted propagation matrix with its uncertainty.
#[derive(Debug, Clone)]
pub struct Characterization {
    /// Ports `N`.
    pub ports: usize,
    /// Fitting-basis elements `K`.
    pub elements: usize,
    /// `A` `[N x K]`, row-major, each row's element 0 real and non-negative.
    pub propagation: Vec<C64>,
    /// Standard deviation of each element of `A`, `sqrt(var Re + var Im)`, in the gauge of `A`.
    pub sigma: Vec<f64>,
    /// The covariance of each row, in the gauge of `A`.
    pub rows: Vec<RowUncertainty>,
    /// RMS intensity residual of each port.
    pub residual_rms: Vec<f64>,
    pub options: SolveOptions,
}

impl Characterization {
    /// Row `p` of `A`.
    pub fn row(&self, p: usize) -> &[C64] {
        &self.propagation[p * self.elements..(p + 1) * self.elements]
    }

    /// Predicted port intensities `|A f|^2` of fitting-basis coordinates `f` `[K]`.
    pub fn intensities(&self, field: &[C64]) -> Vec<f64> {
        (0..self.ports)
            .map(|p| {
                self.row(p)
                    .iter()
                    .zip(field)
                    .map(|(a, f)| a * f)
                    .sum::<C64>()
                    .norm_sqr()
            })
            .collect()
    }

    /// Standard deviations of the predicted intensities of `f` (the rows' covariances propagated).
    pub fn intensity_sigmas(&self, field: &[C64]) -> Vec<f64> {
        (0..self.ports)
            .map(|p| self.rows[p].intensity_sigma(self.row(p), field))
            .collect()
    }

    /// Covariances of all rows `[N x 2K x 2K]`.
    pub fn covariance(&self) -> Vec<f64> {
        self.rows.iter().flat_map(|r| r.covariance.iter().copied()).collect()
    }
}

/// Fits `A` to the probes. `origin` names the data in errors.
pub fn characterize(origin: &str, probes: &ProbeSet, options: SolveOptions) -> Result<Characterization> {
    let (ports, k) = (probes.ports(), probes.elements());
    let noise = options.noise.validated()?;
    let start = match options.method {
        Method::Paper => cross_terms::CrossTermSystem::new(origin, probes)?.solve_rows(),
        Method::Cone => cone::solve_rows(&cross_terms::CrossTermSystem::new(origin, probes)?)?,
        Method::Lifted => lifted::LiftedSystem::new(origin, probes)?.solve_rows(options.refine),
    };
    let mean_intensity = probes.intensities().iter().sum::<f64>() / probes.intensities().len() as f64;
    let fits: Vec<refine::RowFit> = start
        .par_iter()
        .enumerate()
        .map(|(p, row)| {
            refine::refine_row(
                row,
                probes.fields(),
                &probes.port(p),
                &noise,
                mean_intensity,
                options.refine,
            )
        })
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
    let mut propagation = Vec::with_capacity(ports * k);
    let mut sigma = Vec::with_capacity(ports * k);
    let mut rows = Vec::with_capacity(ports);
    let mut residual_rms = Vec::with_capacity(ports);
    for fit in fits {
        propagation.extend(fit.row);
        sigma.extend(fit.uncertainty.element_sigmas());
        rows.push(fit.uncertainty);
        residual_rms.push(fit.residual_rms);
    }
    Ok(Characterization {
        ports,
        elements: k,
        propagation,
        sigma,
        rows,
        residual_rms,
        options,
    })
}

/// Relative Frobenius distance `||A - B D|| / ||B||` after the best phase `D_pp` for each row of
/// `elements` entries.
pub fn row_aligned_error(estimate: &[C64], truth: &[C64], elements: usize) -> f64 {
    let mut distance = 0.0;
    for (e, t) in estimate.chunks_exact(elements).zip(truth.chunks_exact(elements)) {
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
