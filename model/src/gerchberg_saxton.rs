//! Gerchberg-Saxton phase retrieval on the collapsed lantern model (the paper's section 3.3):
//! forward to the ports, keep the modelled phases and impose the measured amplitudes
//! `sqrt(d)`, back to the pupil by the adjoint, keep the pupil phase (the pupil amplitude is
//! imposed by construction), project it on the sensed modes, repeat. The phase update is taken
//! relative to the current estimate, `arg(w conj(u))`, so it never wraps.
//!
//! One iteration is the fixed-point map `c -> G(c) = c + (Z Z^T)^-1 Z arg(w conj(u))` on the `M`
//! coefficients, two passes over the operator (`gs_kernels`). The paper iterates it
//! plainly, and both forms stop when a step `|G(c) - c|` falls below the tolerance. By default the
//! map is Anderson-accelerated (`anderson`) towards the plain iteration's own fixed point:
//!
//! - plain steps first, until the step shrinks by a steady ratio `q` (two consecutive ratios below
//!   one that differ by less than `0.05 (1 - q)`): from flat the plain iteration may first pass by
//!   unstable fixed points, which a root-finder started there would converge to;
//! - then Anderson steps (the plain steps' history included), each kept only if its step
//!   `|G(c) - c|` is no longer than the last kept one's; otherwise the solve goes back to the plain
//!   step from that point and waits for a steady ratio again. (The port-amplitude misfit is no
//!   safeguard: it rises and falls along the plain iteration, and its fixed point is no minimum.)

use faer::linalg::solvers::Solve;
use faer::{Mat, Side};
use num_complex::Complex64 as C64;

use crate::anderson::Anderson;
use crate::error::{ModelError, Result};
use crate::gs_kernels::{GsLayout, GsScratch};
use crate::lantern_model::LanternModel;
use crate::reconstructor::Reconstructor;

/// Consecutive steady step ratios after which the acceleration starts.
const STEADY_STEPS: usize = 2;
/// Largest change between consecutive step ratios `q` that counts as steady, relative to `1 - q`.
const STEADY_SPREAD: f64 = 0.05;

/// How the fixed-point map is iterated.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GsAcceleration {
    /// The paper's algorithm: `c <- G(c)`.
    None,
    /// Anderson acceleration remembering the last `memory` steps, safeguarded (module notes).
    Anderson { memory: usize },
}

/// Iteration limits and acceleration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GsSettings {
    pub max_iterations: usize,
    /// Stop when a step changes the coefficients by less than this (rad). The default, 1e-6 rad,
    /// is four orders below the photon-noise bound at the paper's flux (about 1e-2 rad) and leaves
    /// the residual RMS on the paper's draw unchanged to five digits against 1e-10 rad.
    pub tolerance_rad: f64,
    pub acceleration: GsAcceleration,
}

impl Default for GsSettings {
    fn default() -> Self {
        Self {
            max_iterations: 100,
            tolerance_rad: 1e-6,
            acceleration: GsAcceleration::Anderson { memory: 7 },
        }
    }
}

/// The coefficients a solve reached and the iterations (evaluations of `G`) it took.
#[derive(Debug, Clone, PartialEq)]
pub struct GsSolution {
    pub coefficients: Vec<f64>,
    pub iterations: usize,
}

/// Gerchberg-Saxton on a lantern model, warm-started from another reconstructor if given.
pub struct GerchbergSaxton<'a> {
    model: &'a LanternModel,
    settings: GsSettings,
    warm_start: Option<&'a dyn Reconstructor>,
    layout: GsLayout,
    /// `(Z Z^T)^-1` over the active pixels, `[M x M]`.
    inverse_gram: Vec<f64>,
}

/// Buffers of one solve, so that the iterations do not allocate.
struct Buffers {
    kernel: GsScratch,
    amplitudes: Vec<f64>,
    v: Vec<C64>,
    r: Vec<C64>,
    s: Vec<f64>,
}

impl<'a> GerchbergSaxton<'a> {
    /// A solver on `model`; refused if the modes are linearly dependent on the pupil or the
    /// Anderson memory is zero.
    pub fn new(
        model: &'a LanternModel,
        settings: GsSettings,
        warm_start: Option<&'a dyn Reconstructor>,
    ) -> Result<Self> {
        if settings.acceleration == (GsAcceleration::Anderson { memory: 0 }) {
            return Err(ModelError::Parameter {
                name: "Anderson memory",
                value: 0.0,
                expected: "at least 1 step".into(),
            });
        }
        let (n, m) = (model.n_ports(), model.n_modes());
        let z = model.modes_active();
        let k = z.len() / m;
        let gram = Mat::<f64>::from_fn(m, m, |a, b| (0..k).map(|p| z[a * k + p] * z[b * k + p]).sum());
        let llt = gram
            .llt(Side::Lower)
            .map_err(|_| ModelError::Physics("the sensed modes are linearly dependent on the pupil".into()))?;
        let inverse = llt.solve(Mat::<f64>::identity(m, m));
        let inverse_gram = (0..m * m).map(|i| inverse[(i / m, i % m)]).collect();
        let (active, amplitude) = (model.active(), model.pupil_amplitude());
        let pixels = model.pupil_pixels() * model.pupil_pixels();
        let t = model.to_ports();
        let layout = GsLayout::new(z, m, n, |row, k| match active.get(k) {
            Some(&p) => t[row * pixels + p] * amplitude[p],
            None => C64::default(),
        });
        Ok(Self {
            model,
            settings,
            warm_start,
            layout,
            inverse_gram,
        })
    }

    /// One evaluation `g = G(c)`; returns the step `|g - c|`.
    fn map(&self, c: &[f64], buffers: &mut Buffers, g: &mut [f64]) -> f64 {
        let b = buffers;
        self.layout.forward(c, &mut b.kernel, &mut b.v);
        for ((r, z), a) in b.r.iter_mut().zip(&b.v).zip(&b.amplitudes) {
            let norm = z.norm();
            *r = if norm > 0.0 { z * (a / norm) } else { C64::new(*a, 0.0) };
        }
        self.layout.back(&b.r, &mut b.kernel, &mut b.s);
        let m = c.len();
        for (i, gi) in g.iter_mut().enumerate() {
            let row = &self.inverse_gram[i * m..(i + 1) * m];
            *gi = c[i] + row.iter().zip(&b.s).map(|(p, s)| p * s).sum::<f64>();
        }
        g.iter().zip(c).map(|(a, b)| (a - b) * (a - b)).sum::<f64>().sqrt()
    }

    /// Iterates from the warm start's estimate (flat without one) on the measured intensities.
    pub fn solve(&self, measured: &[f64]) -> GsSolution {
        let start = self
            .warm_start
            .map_or_else(|| vec![0.0; self.model.n_modes()], |r| r.reconstruct_checked(measured));
        self.solve_from(&start, measured)
    }

    /// Iterates from `start` on the measured intensities.
    pub fn solve_from(&self, start: &[f64], measured: &[f64]) -> GsSolution {
        let (n, m) = (self.model.n_ports(), self.model.n_modes());
        let mut buffers = Buffers {
            kernel: self.layout.scratch(),
            amplitudes: measured.iter().map(|d| d.max(0.0).sqrt()).collect(),
            v: vec![C64::default(); n],
            r: vec![C64::default(); n],
            s: vec![0.0; m],
        };
        let (tolerance, limit) = (self.settings.tolerance_rad, self.settings.max_iterations);
        let mut x = start.to_vec();
        let mut g = vec![0.0; m];
        let GsAcceleration::Anderson { memory } = self.settings.acceleration else {
            for iteration in 0..limit {
                let step = self.map(&x, &mut buffers, &mut g);
                x.copy_from_slice(&g);
                if step < tolerance {
                    return GsSolution {
                        coefficients: x,
                        iterations: iteration + 1,
                    };
                }
            }
            return GsSolution {
                coefficients: x,
                iterations: limit,
            };
        };
        let mut anderson = Anderson::new(m, memory);
        // The last kept point's step and image; whether the current point is an Anderson step.
        let (mut kept_step, mut kept_g) = (f64::INFINITY, x.clone());
        let (mut accelerating, mut extrapolated) = (false, false);
        let (mut previous_ratio, mut steady) = (f64::NAN, 0);
        let mut next = vec![0.0; m];
        for iteration in 0..limit {
            let step = self.map(&x, &mut buffers, &mut g);
            if extrapolated && (step.is_nan() || step > kept_step) {
                x.copy_from_slice(&kept_g);
                anderson.reset();
                (accelerating, extrapolated, steady, previous_ratio) = (false, false, 0, f64::NAN);
                continue;
            }
            if step < tolerance {
                return GsSolution {
                    coefficients: g,
                    iterations: iteration + 1,
                };
            }
            if !accelerating {
                let ratio = step / kept_step;
                let is_steady = ratio < 1.0 && (ratio - previous_ratio).abs() < STEADY_SPREAD * (1.0 - ratio);
                steady = if is_steady { steady + 1 } else { 0 };
                previous_ratio = ratio;
                accelerating = steady >= STEADY_STEPS;
            }
            kept_step = step;
            kept_g.copy_from_slice(&g);
            extrapolated = anderson.step(&x, &g, &mut next) && accelerating;
            x.copy_from_slice(if extrapolated { &next } else { &g });
        }
        GsSolution {
            coefficients: kept_g,
            iterations: limit,
        }
    }
}

impl Reconstructor for GerchbergSaxton<'_> {
    fn name(&self) -> &str {
        "gs"
    }

    fn n_ports(&self) -> usize {
        self.model.n_ports()
    }

    fn n_modes(&self) -> usize {
        self.model.n_modes()
    }

    fn reconstruct_checked(&self, intensities: &[f64]) -> Vec<f64> {
        self.solve(intensities).coefficients
    }
}
