//! The pyramid's modal reconstructor: an interaction matrix by push-pull of every DM mode about
//! a flat wavefront, `IM[:, k] = (s(+a Z_k) - s(-a Z_k)) / (2a)`, inverted with a Tikhonov term
//! relative to its largest singular value (hcipy's `inverse_tikhonov(IM, rcond)`). The command
//! matrix is kept in single precision: the product with the ~10^4 signals is memory bound.

use lantern_model::dense::{Regularisation, regularised_pseudo_inverse};
use num_complex::Complex64 as C64;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::error::{Result, parameter_error, require_positive};
use crate::modal_dm::ModalDm;
use crate::pupil::Pupil;
use crate::pyramid::ModulatedPyramid;

/// Push-pull amplitude and regularisation.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PyramidCalibrationSpec {
    pub push_pull_rad: f64,
    pub tikhonov_rcond: f64,
}

impl Default for PyramidCalibrationSpec {
    fn default() -> Self {
        Self {
            push_pull_rad: 0.01,
            tikhonov_rcond: 1e-3,
        }
    }
}

/// Signals to DM-mode coefficients (radians of the residual wavefront).
#[derive(Debug, Clone)]
pub struct PyramidReconstructor {
    n_modes: usize,
    n_signals: usize,
    /// `[K x S]`.
    command: Vec<f32>,
    /// Singular values of the interaction matrix, descending.
    pub singular_values: Vec<f64>,
}

impl PyramidReconstructor {
    /// Measures the interaction matrix of `pyramid` over the modes of `dm` (in parallel over
    /// modes, `progress` called once per mode) and inverts it.
    pub fn calibrate(
        pupil: &Pupil,
        dm: &ModalDm,
        pyramid: &ModulatedPyramid,
        spec: PyramidCalibrationSpec,
        progress: &(dyn Fn() + Sync),
    ) -> Result<Self> {
        let a = spec.push_pull_rad;
        require_positive("pyramid calibration", "push_pull_rad", a, "> 0 rad")?;
        let rcond = spec.tikhonov_rcond;
        if !(rcond.is_finite() && rcond >= 0.0) {
            return Err(parameter_error("pyramid calibration", "tikhonov_rcond", rcond, ">= 0"));
        }
        let (k, s) = (dm.n_modes(), pyramid.n_signals());
        let pixels = pupil.amplitude.len();
        let columns: Vec<Vec<f64>> = (0..k)
            .into_par_iter()
            .map(|mode| {
                let mut commands = vec![0.0; k];
                commands[mode] = 1.0;
                let mut shape = vec![0.0; pixels];
                dm.phase_into(&commands, &mut shape);
                let mut field = vec![C64::default(); pixels];
                let mut push = |sign: f64| {
                    let phase: Vec<f64> = shape.iter().map(|z| sign * a * z).collect();
                    pupil.field_into(&phase, &mut field);
                    pyramid.signal(&field)
                };
                let (plus, minus) = (push(1.0), push(-1.0));
                progress();
                plus.iter().zip(minus).map(|(p, m)| (p - m) / (2.0 * a)).collect()
            })
            .collect();
        let interaction: Vec<f64> = (0..s).flat_map(|i| columns.iter().map(move |c| c[i])).collect();
        let inverse = regularised_pseudo_inverse(&interaction, s, k, Regularisation::RelativeTikhonov { rcond })?;
        Ok(Self {
            n_modes: k,
            n_signals: s,
            command: inverse.matrix.iter().map(|&v| v as f32).collect(),
            singular_values: inverse.singular_values,
        })
    }

    /// Number of modes it returns.
    pub fn n_modes(&self) -> usize {
        self.n_modes
    }

    /// Modal coefficients of a pyramid signal.
    pub fn reconstruct(&self, signal: &[f64]) -> Vec<f64> {
        assert_eq!(signal.len(), self.n_signals, "pyramid signal");
        let s: Vec<f32> = signal.iter().map(|&v| v as f32).collect();
        self.command
            .par_chunks_exact(self.n_signals)
            .map(|row| {
                let mut d = 0.0f32;
                dot_f32(row, &s, &mut d);
                d as f64
            })
            .collect()
    }
}

lantern_model::multiversion! {
    /// `out = a . b`.
    fn dot_f32(a: &[f32], b: &[f32], out: &mut f32) => dot_kernel
}

/// Dot product with independent partial sums, so that it vectorises; `a`, a row of the command
/// matrix streamed from memory, is prefetched 2 KB ahead.
#[inline(always)]
fn dot_kernel<const FMA: bool>(a: &[f32], b: &[f32], out: &mut f32) {
    const LANES: usize = 16;
    const AHEAD: usize = 32;
    let mut partial = [0.0f32; LANES];
    let (ac, bc) = (a.chunks_exact(LANES), b.chunks_exact(LANES));
    let tail: f32 = ac.remainder().iter().zip(bc.remainder()).map(|(x, y)| x * y).sum();
    for (i, (x, y)) in ac.zip(bc).enumerate() {
        lantern_model::simd::prefetch(a, (i + AHEAD) * LANES);
        for l in 0..LANES {
            partial[l] = if FMA {
                x[l].mul_add(y[l], partial[l])
            } else {
                partial[l] + x[l] * y[l]
            };
        }
    }
    *out = partial.iter().sum::<f32>() + tail;
}
