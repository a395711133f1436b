//! Gerchberg-Saxton phase retrieval on the collapsed lantern model (the paper's section 3.3):
//! forward to the ports, keep the modelled phases and impose the measured amplitudes
//! `sqrt(d)`, back to the pupil by the adjoint, keep the pupil phase (the pupil amplitude is
//! imposed by construction), project it on the sensed modes, repeat. The phase update is taken
//! relative to the current estimate, `arg(w conj(u))`, so it never wraps.

use faer::linalg::solvers::Solve;
use faer::{Mat, Side};
use num_complex::Complex64 as C64;

use crate::error::{ModelError, Result};
use crate::lantern_model::LanternModel;
use crate::reconstructor::Reconstructor;

/// Iteration limits.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GsSettings {
    pub max_iterations: usize,
    /// Stop when a step changes the coefficients by less than this (rad).
    pub tolerance_rad: f64,
}

impl Default for GsSettings {
    fn default() -> Self {
        Self {
            max_iterations: 100,
            tolerance_rad: 1e-10,
        }
    }
}

/// Gerchberg-Saxton on a lantern model, warm-started from another reconstructor if given.
pub struct GerchbergSaxton<'a> {
    model: &'a LanternModel,
    settings: GsSettings,
    warm_start: Option<&'a dyn Reconstructor>,
    /// `(Z Z^T)^-1 Z` over the active pixels, `[M x K]`: the least-squares projection on the modes.
    projection: Vec<f64>,
}

impl<'a> GerchbergSaxton<'a> {
    /// A solver on `model`; refused if the modes are linearly dependent on the pupil.
    pub fn new(
        model: &'a LanternModel,
        settings: GsSettings,
        warm_start: Option<&'a dyn Reconstructor>,
    ) -> Result<Self> {
        let m = model.n_modes();
        let z = model.modes_active();
        let k = z.len() / m;
        let gram = Mat::<f64>::from_fn(m, m, |a, b| (0..k).map(|p| z[a * k + p] * z[b * k + p]).sum());
        let llt = gram
            .llt(Side::Lower)
            .map_err(|_| ModelError::Physics("the sensed modes are linearly dependent on the pupil".into()))?;
        let zm = Mat::<f64>::from_fn(m, k, |a, p| z[a * k + p]);
        let p = llt.solve(&zm);
        let projection = (0..m)
            .flat_map(|a| (0..k).map(move |q| (a, q)))
            .map(|(a, q)| p[(a, q)])
            .collect();
        Ok(Self {
            model,
            settings,
            warm_start,
            projection,
        })
    }

    /// Iterates from `start`; returns the coefficients and the iterations taken.
    pub fn solve_from(&self, start: &[f64], measured: &[f64]) -> (Vec<f64>, usize) {
        let model = self.model;
        let (n, m) = (model.n_ports(), model.n_modes());
        let mut ws = model.workspace();
        let amplitudes: Vec<f64> = measured.iter().map(|d| d.max(0.0).sqrt()).collect();
        let k = self.projection.len() / m;
        let mut back = vec![C64::default(); k];
        let mut dphi = vec![0.0; k];
        let mut c = start.to_vec();
        let mut replaced = vec![C64::default(); n];
        for iteration in 0..self.settings.max_iterations {
            let v = model.port_amplitudes_with(&c, &mut ws);
            for ((r, z), a) in replaced.iter_mut().zip(v).zip(&amplitudes) {
                let norm = z.norm();
                *r = if norm > 0.0 { z * (a / norm) } else { C64::new(*a, 0.0) };
            }
            model.adjoint_ports(&replaced, &mut back);
            // Phase change of each pixel against the current estimate u = cos + i sin, then its
            // least-squares projection on the modes.
            for ((d, w), (cu, su)) in dphi.iter_mut().zip(&back).zip(ws.cos.iter().zip(&ws.sin)) {
                let (re, im) = (w.re * cu + w.im * su, w.im * cu - w.re * su);
                *d = if re == 0.0 && im == 0.0 { 0.0 } else { im.atan2(re) };
            }
            let step: Vec<f64> = self
                .projection
                .chunks_exact(k)
                .map(|row| row.iter().zip(&dphi).map(|(p, d)| p * d).sum())
                .collect();
            let change = step.iter().map(|s| s * s).sum::<f64>().sqrt();
            for (ci, s) in c.iter_mut().zip(&step) {
                *ci += s;
            }
            if change < self.settings.tolerance_rad {
                return (c, iteration + 1);
            }
        }
        (c, self.settings.max_iterations)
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
        let start = self.warm_start.map_or_else(
            || vec![0.0; self.model.n_modes()],
            |r| r.reconstruct_checked(intensities),
        );
        self.solve_from(&start, intensities).0
    }
}
