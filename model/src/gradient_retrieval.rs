//! Gradient phase retrieval: the modal coefficients that minimise the weighted misfit
//! `1/2 sum_n w_n (y_n(c) - d_n)^2` between modelled and measured intensities, by
//! Levenberg-Marquardt steps `(J^T W J + mu diag(J^T W J)) delta = -J^T W r` on the exact Jacobian
//! (Marquardt 1963), from a warm start and from seeded extra starts; the best misfit wins.
//!
//! Focal-plane intensities are nearly blind to the twin image `phi(r) -> -phi(-r)`, which flips
//! the sign of the even modes (`Z(-r) = Z(r)`: focus, astigmatism, ...) and keeps the odd ones, so
//! every local solution's twin is tried as a start too.
//!
//! With [`PortFlux::Matched`] the model is compared at the measured total flux
//! ([`crate::port_flux`]): the misfit of the ports' shape, blind to a drop of every port alike.
//!
//! With the ports' photon noise given ([`GradientSettings::noise_photons`]) the solve stops at the
//! first iterate that explains the ports to within that noise (Morozov's discrepancy principle,
//! Morozov 1966; Engl, Hanke & Neubauer 1996, ch. 4.3): beyond it a least-squares step fits the
//! noise, and from a start that is linear in the ports (the loop's) the estimate stays where the
//! noise cannot tell it from the data.

use faer::linalg::solvers::Solve as _;
use faer::{Mat, Side};
use rand::SeedableRng;
use rand::rngs::StdRng;
use rand_distr::{Distribution, StandardNormal};

use crate::lantern_model::{LanternModel, Workspace};
use crate::port_flux::{PortFlux, match_jacobian_to_flux, scale_to_flux};
use crate::reconstructor::Reconstructor;

/// How the misfit is weighted.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Weighting {
    /// All ports alike.
    Uniform,
    /// Poisson photon noise: `w_n = 1 / max(d_n, floor)`.
    Photon { floor: f64 },
}

/// Settings of the solver.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GradientSettings {
    pub max_iterations: usize,
    /// Stop when the misfit falls below this.
    pub tolerance: f64,
    /// Stop at a minimum that does not fit the ports exactly (the modes cannot describe the
    /// field, or noise): when the Gauss-Newton model of the misfit promises less than this
    /// fraction of it, `g^T N^-1 g / 2 <= relative_tolerance x misfit` (scale-free; in effect
    /// the residual orthogonal to the Jacobian's columns, as MINPACK's `gtol`). The promise is
    /// the Gauss-Newton model's: where the residual is large its curvature term, which `N`
    /// leaves out, can make the true remaining decrease larger.
    pub relative_tolerance: f64,
    /// Also solve from the twin image of each local solution that does not explain the ports
    /// exactly (a global search; a local solve in a closed loop, near its warm start, skips it).
    pub twin_image: bool,
    /// Starts beyond the warm start, drawn in a ball of `start_radius_rad` RMS.
    pub extra_starts: usize,
    pub start_radius_rad: f64,
    pub seed: u64,
    pub weighting: Weighting,
    /// Absolute intensities, or their shape at the measured total flux.
    pub flux: PortFlux,
    /// Photons `P` a frame behind the ports, read as counts over `P` (Poisson variance `d_n / P`
    /// a port): an iterate whose misfit is at most the noise's own, `sum_n w_n d_n / (2 P)` (the
    /// true coefficients' expected misfit on absolute ports), stops the solve
    /// ([`Stop::WithinNoise`]); `None`: noise free. Ports scaled by `k` to a flux and read
    /// flux-matched have a truth's misfit of `k (1 - sum_n pi_n^2)` times that (`pi_n` the
    /// ports' shares; the matched scale takes one degree of freedom), which this threshold leaves
    /// out: for `k > 1` (ports scaled up from a lower coupled flux) the solve stops later, nearer
    /// the converged one. With extra starts or the twin image the first start whose solve is
    /// within the noise wins, not the lowest misfit.
    pub noise_photons: Option<f64>,
}

impl Default for GradientSettings {
    fn default() -> Self {
        Self {
            max_iterations: 100,
            tolerance: 1e-24,
            relative_tolerance: 1e-10,
            twin_image: true,
            extra_starts: 16,
            start_radius_rad: 0.6,
            seed: 1,
            weighting: Weighting::Uniform,
            flux: PortFlux::Absolute,
            noise_photons: None,
        }
    }
}

/// Levenberg-Marquardt phase retrieval on a lantern model.
pub struct GradientRetrieval<'a> {
    model: &'a LanternModel,
    settings: GradientSettings,
    warm_start: Option<&'a dyn Reconstructor>,
    /// `-1` for the even modes, `+1` for the odd ones: the twin image's sign of each coefficient.
    twin_signs: Vec<f64>,
}

/// The twin-image sign of each mode: `-1` where `Z(-r) = Z(r)` on the pupil grid (even), `+1`
/// where `Z(-r) = -Z(r)` (odd), `0` for modes of no definite parity (left alone).
pub fn twin_signs(model: &LanternModel) -> Vec<f64> {
    let p = model.pupil_pixels();
    model
        .modes()
        .chunks_exact(p * p)
        .map(|z| {
            let (mut same, mut norm) = (0.0, 0.0);
            for (i, v) in z.iter().enumerate() {
                same += v * z[p * p - 1 - i];
                norm += v * v;
            }
            let parity = if norm > 0.0 { same / norm } else { 0.0 };
            if parity > 0.99 {
                -1.0
            } else if parity < -0.99 {
                1.0
            } else {
                0.0
            }
        })
        .collect()
}

/// Why a Levenberg-Marquardt solve stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stop {
    /// The misfit fell below `tolerance`: the model explains the ports.
    Explained,
    /// The Gauss-Newton model promised less than `relative_tolerance` of the misfit: a minimum
    /// that does not explain the ports.
    Converged,
    /// No damped step lowered the misfit (or the step fell below 1e-15 rad).
    Stalled,
    /// `max_iterations` ran out.
    MaxIterations,
    /// The misfit fell to the photon noise's own ([`GradientSettings::noise_photons`]): the
    /// model explains the ports as well as the noise lets anything explain them.
    WithinNoise,
}

/// A solve from one start.
#[derive(Debug, Clone, PartialEq)]
pub struct Solve {
    pub coefficients: Vec<f64>,
    /// `sum_n w_n (I_n(c) - y_n)^2 / 2`.
    pub misfit: f64,
    /// Gauss-Newton systems solved (each one Jacobian, and one intensities evaluation a trial).
    pub iterations: usize,
    pub stop: Stop,
}

/// `(N + mu diag(N)) x = rhs` by Cholesky, each diagonal element floored at 1e-12 before it is
/// scaled; `None` where the damped matrix has no factor.
fn solve_damped(normal: &Mat<f64>, mu: f64, rhs: &[f64]) -> Option<Vec<f64>> {
    let m = rhs.len();
    let damped = Mat::<f64>::from_fn(m, m, |a, b| {
        normal[(a, b)] + if a == b { mu * normal[(a, a)].max(1e-12) } else { 0.0 }
    });
    let llt = damped.llt(Side::Lower).ok()?;
    let x = llt.solve(&Mat::<f64>::from_fn(m, 1, |a, _| rhs[a]));
    Some((0..m).map(|a| x[(a, 0)]).collect())
}

/// The misfit reduction `g^T N^-1 g / 2` that the Gauss-Newton model with normal matrix `N`
/// promises from a point of gradient `g` (`N` ridged by 1e-12 of its diagonal); infinite where
/// it has no Cholesky factor (no promise can be read, so the solver goes on).
fn gauss_newton_gain(normal: &Mat<f64>, gradient: &[f64]) -> f64 {
    solve_damped(normal, 1e-12, gradient).map_or(f64::INFINITY, |x| {
        0.5 * gradient.iter().zip(&x).map(|(g, x)| g * x).sum::<f64>()
    })
}

impl<'a> GradientRetrieval<'a> {
    /// A solver on `model`, warm-started from `warm_start` (else from flat).
    pub fn new(model: &'a LanternModel, settings: GradientSettings, warm_start: Option<&'a dyn Reconstructor>) -> Self {
        Self {
            model,
            settings,
            warm_start,
            twin_signs: twin_signs(model),
        }
    }

    /// Solves from `start`, then (with `twin_image`) from the twin of the solution found; the
    /// better one.
    fn solve_with_twin(&self, start: &[f64], measured: &[f64], weights: &[f64]) -> (Vec<f64>, f64) {
        let (c, chi) = self.solve_from(start, measured, weights);
        if self.explains(chi, measured, weights) || !self.settings.twin_image {
            return (c, chi);
        }
        let twin: Vec<f64> = c
            .iter()
            .zip(&self.twin_signs)
            .map(|(v, s)| if *s == 0.0 { *v } else { v * s })
            .collect();
        let (t, chi_t) = self.solve_from(&twin, measured, weights);
        if chi_t < chi { (t, chi_t) } else { (c, chi) }
    }

    /// The misfit below which the ports are explained: `tolerance`, or the photon noise's own
    /// misfit where it is larger.
    fn explained_below(&self, measured: &[f64], weights: &[f64]) -> f64 {
        let noise = self.settings.noise_photons.map_or(0.0, |photons| {
            0.5 * measured.iter().zip(weights).map(|(d, w)| w * d.max(0.0)).sum::<f64>() / photons
        });
        self.settings.tolerance.max(noise)
    }

    /// Whether a misfit `chi` explains `measured` ([`Self::explained_below`]).
    fn explains(&self, chi: f64, measured: &[f64], weights: &[f64]) -> bool {
        chi < self.explained_below(measured, weights)
    }

    fn weights(&self, measured: &[f64]) -> Vec<f64> {
        match self.settings.weighting {
            Weighting::Uniform => vec![1.0; measured.len()],
            Weighting::Photon { floor } => measured.iter().map(|d| 1.0 / d.max(floor)).collect(),
        }
    }

    /// Levenberg-Marquardt from `start`: the final coefficients and misfit.
    pub fn solve_from(&self, start: &[f64], measured: &[f64], weights: &[f64]) -> (Vec<f64>, f64) {
        let solve = self.solve_reported(start, measured, weights);
        (solve.coefficients, solve.misfit)
    }

    /// Levenberg-Marquardt from `start`, with its iterations and why it stopped.
    pub fn solve_reported(&self, start: &[f64], measured: &[f64], weights: &[f64]) -> Solve {
        let model = self.model;
        let (n, m) = (model.n_ports(), model.n_modes());
        let mut ws = model.workspace();
        let (mut y, mut j) = (vec![0.0; n], vec![0.0; n * m]);
        let misfit = |y: &[f64]| -> f64 { (0..n).map(|i| 0.5 * weights[i] * (y[i] - measured[i]).powi(2)).sum() };
        let flux: f64 = measured.iter().sum();
        let matched = self.settings.flux.is_matched() && flux > 0.0;
        // The intensities and Jacobian at the point `ws` was last evaluated at (the start, then
        // each accepted trial), matched to the measured flux where the ports are normalised.
        let jacobian_here = |y: &mut [f64], j: &mut [f64], ws: &Workspace| {
            model.jacobian_at_workspace(ws, y, j);
            if matched {
                match_jacobian_to_flux(y, j, m, flux);
            }
        };
        let mut c = start.to_vec();
        model.port_amplitudes_with(&c, &mut ws);
        jacobian_here(&mut y, &mut j, &ws);
        let mut chi = misfit(&y);
        let mut mu = 1e-3;
        let mut trial = vec![0.0; m];
        let mut y_trial = vec![0.0; n];
        let mut stop = Stop::MaxIterations;
        let mut iterations = 0;
        let noise_misfit = self.explained_below(measured, weights);
        for _ in 0..self.settings.max_iterations {
            if chi < self.settings.tolerance {
                stop = Stop::Explained;
                break;
            }
            if chi < noise_misfit {
                stop = Stop::WithinNoise;
                break;
            }
            let gradient: Vec<f64> = (0..m)
                .map(|a| (0..n).map(|i| weights[i] * j[i * m + a] * (y[i] - measured[i])).sum())
                .collect();
            let normal = Mat::<f64>::from_fn(m, m, |a, b| {
                (0..n).map(|i| weights[i] * j[i * m + a] * j[i * m + b]).sum()
            });
            if gauss_newton_gain(&normal, &gradient) <= self.settings.relative_tolerance * chi {
                stop = Stop::Converged;
                break;
            }
            iterations += 1;
            let descent: Vec<f64> = gradient.iter().map(|g| -g).collect();
            let mut improved = false;
            for _ in 0..30 {
                let Some(delta) = solve_damped(&normal, mu, &descent) else {
                    mu *= 10.0;
                    continue;
                };
                for a in 0..m {
                    trial[a] = c[a] + delta[a];
                }
                model.intensities_into(&trial, &mut y_trial, &mut ws);
                if matched {
                    scale_to_flux(&mut y_trial, flux);
                }
                let chi_trial = misfit(&y_trial);
                if chi_trial < chi {
                    let step: f64 = delta.iter().map(|d| d * d).sum::<f64>().sqrt();
                    c.copy_from_slice(&trial);
                    chi = chi_trial;
                    mu = (mu / 3.0).max(1e-15);
                    improved = step > 1e-15;
                    break;
                }
                mu *= 4.0;
            }
            if !improved {
                stop = Stop::Stalled;
                break;
            }
            // `ws` holds the accepted trial's forward pass.
            jacobian_here(&mut y, &mut j, &ws);
        }
        if stop == Stop::MaxIterations && chi < self.settings.tolerance {
            stop = Stop::Explained;
        } else if stop == Stop::MaxIterations && chi < noise_misfit {
            stop = Stop::WithinNoise;
        }
        Solve {
            coefficients: c,
            misfit: chi,
            iterations,
            stop,
        }
    }
}

impl Reconstructor for GradientRetrieval<'_> {
    fn name(&self) -> &str {
        "gradient"
    }

    fn n_ports(&self) -> usize {
        self.model.n_ports()
    }

    fn n_modes(&self) -> usize {
        self.model.n_modes()
    }

    fn reconstruct_checked(&self, intensities: &[f64]) -> Vec<f64> {
        let m = self.model.n_modes();
        let weights = self.weights(intensities);
        let warm = self
            .warm_start
            .map_or_else(|| vec![0.0; m], |r| r.reconstruct_checked(intensities));
        let (mut best, mut best_chi) = self.solve_with_twin(&warm, intensities, &weights);
        let mut rng = StdRng::seed_from_u64(self.settings.seed);
        for _ in 0..self.settings.extra_starts {
            if self.explains(best_chi, intensities, &weights) {
                break;
            }
            let draw: Vec<f64> = (0..m).map(|_| StandardNormal.sample(&mut rng)).collect();
            let norm = draw.iter().map(|v: &f64| v * v).sum::<f64>().sqrt().max(1e-300);
            let start: Vec<f64> = draw.iter().map(|v| v * self.settings.start_radius_rad / norm).collect();
            let (c, chi) = self.solve_with_twin(&start, intensities, &weights);
            if chi < best_chi {
                (best, best_chi) = (c, chi);
            }
        }
        best
    }
}
