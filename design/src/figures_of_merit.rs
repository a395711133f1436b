//! Figures of merit of a lantern model for wavefront sensing.
//!
//! - Sensitivity: the Cramer-Rao bound at flat. With `N_ph` photons entering the focal plane,
//!   port `k` counts `n_k ~ Poisson(N_ph I_k(a))`, whose Fisher information is
//!   `F = N_ph sum_k J_k J_k^T / I_k` (`J = dI/da`, Kay 1993, eq. 3.31 for Poisson data). Any
//!   unbiased estimator then has `sum_m var(a_m) >= trace(F^-1)`, and since the Zernikes are unit
//!   RMS, `crb_rad = sqrt(trace F^-1)` bounds the RMS wavefront error in radians. With
//!   `B = diag(I^-1/2) J = U S V^T`, `trace F^-1 = sum 1/s_i^2 / N_ph`; the condition number of
//!   `J` is reported beside it.
//! - Range: the residual RMS of the gradient reconstructor (warm-started from the linear one) on
//!   random mixtures of the sensed modes at a given input RMS.
//! - Throughput: the flat-PSF power coupled into the ports.
//!
//! The quantum limit beside them: no measurement of the light can beat the quantum Fisher
//! information `Q = 4 N_ph (<Z_i Z_j> - <Z_i><Z_j>)` (averages over the pupil's intensity;
//! Braunstein & Caves 1994), so `crb_rad >= sqrt(trace Q^-1)`, about `sqrt(M / (4 N_ph))` for
//! unit-RMS modes: the headroom any design has left.

use lantern_calib::{LinearReconstructor, Regularisation};
use lantern_model::dense::singular_values;
use lantern_model::gradient_retrieval::{GradientRetrieval, GradientSettings};
use lantern_model::{LanternModel, Reconstructor};
use rand::SeedableRng;
use rand::rngs::StdRng;
use rand_distr::{Distribution, StandardNormal};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::error::{DesignError, Result};

/// How the figures are computed.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MeritSettings {
    /// Photons entering the focal plane per frame (the CRB scales as `1/sqrt(photons)`).
    pub photons: f64,
    /// Total RMS of the random mixtures of the range figure.
    pub range_input_rms_rad: f64,
    /// Mixtures drawn for the range figure (0: not computed).
    pub range_samples: usize,
    /// Random starts of the gradient solver beyond its linear warm start.
    pub range_extra_starts: usize,
    /// Seed of the mixtures and of the solver's starts.
    pub seed: u64,
}

impl Default for MeritSettings {
    fn default() -> Self {
        Self {
            photons: 1e5,
            range_input_rms_rad: 0.8,
            range_samples: 64,
            range_extra_starts: 0,
            seed: 1,
        }
    }
}

impl MeritSettings {
    /// Checks the settings.
    pub fn validated(self) -> Result<Self> {
        for (name, v) in [
            ("photons", self.photons),
            ("range_input_rms_rad", self.range_input_rms_rad),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(DesignError::Parameter {
                    name: name.into(),
                    value: v,
                    expected: "a finite number > 0".into(),
                });
            }
        }
        Ok(self)
    }
}

/// The figures of merit of one lantern model.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FiguresOfMerit {
    /// `sqrt(trace F^-1)` at flat, radians RMS (infinite where a mode is unseen at flat).
    pub crb_rad: f64,
    /// Largest over smallest singular value of the Jacobian at flat.
    pub condition_number: f64,
    /// Residual RMS of the gradient reconstructor on the range mixtures (NaN when not computed).
    pub range_rms_rad: f64,
    /// Flat-PSF power in the ports, a fraction of the power entering the focal plane.
    pub throughput: f64,
}

/// The Jacobian at flat weighted by `I^-1/2` (rows of ports that see no light dropped) and the
/// flat intensities.
fn whitened_jacobian(model: &LanternModel) -> (Vec<f64>, usize) {
    let m = model.n_modes();
    let (y, j) = model.jacobian(&vec![0.0; m]);
    let floor = 1e-14 * y.iter().copied().fold(0.0, f64::max);
    let mut rows = 0;
    let mut b = Vec::with_capacity(j.len());
    for (k, &yk) in y.iter().enumerate() {
        if yk > floor {
            b.extend(j[k * m..(k + 1) * m].iter().map(|v| v / yk.sqrt()));
            rows += 1;
        }
    }
    (b, rows)
}

/// The Fisher information `[M x M]` of the port counts at flat for `photons` photons.
pub fn fisher_information(model: &LanternModel, photons: f64) -> Vec<f64> {
    let m = model.n_modes();
    let (b, rows) = whitened_jacobian(model);
    let mut f = vec![0.0; m * m];
    for r in 0..rows {
        let row = &b[r * m..(r + 1) * m];
        for i in 0..m {
            for k in 0..m {
                f[i * m + k] += photons * row[i] * row[k];
            }
        }
    }
    f
}

/// The Cramer-Rao bound `sqrt(trace F^-1)` at flat, radians RMS, for `photons` photons.
pub fn cramer_rao_bound_rad(model: &LanternModel, photons: f64) -> f64 {
    let m = model.n_modes();
    let (b, rows) = whitened_jacobian(model);
    if rows < m {
        return f64::INFINITY;
    }
    let s = singular_values(&b, rows, m);
    let smax = s.first().copied().unwrap_or(0.0);
    if s.iter().any(|&v| v.is_nan() || v <= 1e-12 * smax) {
        return f64::INFINITY;
    }
    (s.iter().map(|v| 1.0 / (v * v)).sum::<f64>() / photons).sqrt()
}

/// The quantum Cramer-Rao bound `sqrt(trace Q^-1)` of the model's pupil and modes for `photons`
/// photons, radians RMS: a floor under every design's `crb_rad`.
pub fn quantum_limit_rad(model: &LanternModel, photons: f64) -> f64 {
    let (m, pixels) = (model.n_modes(), model.pupil_pixels() * model.pupil_pixels());
    let amplitude = model.pupil_amplitude();
    let power: f64 = amplitude.iter().map(|a| a * a).sum();
    let modes = model.modes();
    let mean: Vec<f64> = (0..m)
        .map(|i| {
            (0..pixels)
                .map(|p| amplitude[p].powi(2) * modes[i * pixels + p])
                .sum::<f64>()
                / power
        })
        .collect();
    // Q = 4 N C with C the intensity-weighted covariance of the modes; C = L^T L with the rows of
    // L the weighted, centred modes, so trace Q^-1 = sum 1/s^2 / (4 N) over L's singular values.
    let mut l = vec![0.0; pixels * m];
    for p in 0..pixels {
        let w = amplitude[p] / power.sqrt();
        for i in 0..m {
            l[p * m + i] = w * (modes[i * pixels + p] - mean[i]);
        }
    }
    let s = singular_values(&l, pixels, m);
    (s.iter().map(|v| 1.0 / (v * v)).sum::<f64>() / (4.0 * photons)).sqrt()
}

/// Condition number of the Jacobian at flat.
pub fn condition_number(model: &LanternModel) -> f64 {
    let (_, j) = model.jacobian(&vec![0.0; model.n_modes()]);
    let s = singular_values(&j, model.n_ports(), model.n_modes());
    s.first().copied().unwrap_or(0.0) / s.last().copied().unwrap_or(0.0)
}

/// Random mixtures `[S x M]`: Gaussian directions scaled to `rms_rad` total RMS.
pub fn random_mixtures(samples: usize, modes: usize, rms_rad: f64, seed: u64) -> Vec<f64> {
    let mut rng = StdRng::seed_from_u64(seed);
    let mut out = Vec::with_capacity(samples * modes);
    for _ in 0..samples {
        let draw: Vec<f64> = (0..modes).map(|_| StandardNormal.sample(&mut rng)).collect();
        let norm = draw.iter().map(|v| v * v).sum::<f64>().sqrt().max(1e-300);
        out.extend(draw.iter().map(|v| v * rms_rad / norm));
    }
    out
}

/// Residual RMS `sqrt(mean |a_rec - a|^2)` of the gradient reconstructor, warm-started from the
/// linear one, on the range mixtures (noise free).
pub fn range_rms_rad(model: &LanternModel, settings: &MeritSettings) -> Result<f64> {
    let m = model.n_modes();
    if settings.range_samples == 0 {
        return Ok(f64::NAN);
    }
    let truth = random_mixtures(settings.range_samples, m, settings.range_input_rms_rad, settings.seed);
    let linear = LinearReconstructor::calibrate(model, 0.01, Regularisation::Cutoff { fraction: 1e-3 })?;
    let gradient = GradientRetrieval::new(
        model,
        GradientSettings {
            extra_starts: settings.range_extra_starts,
            seed: settings.seed,
            ..GradientSettings::default()
        },
        Some(&linear),
    );
    // Collected in order and summed in order: the figure does not depend on the thread count.
    let per_sample: Vec<f64> = truth
        .par_chunks_exact(m)
        .map(|a| {
            let recovered = gradient.reconstruct_checked(&model.intensities(a));
            recovered.iter().zip(a).map(|(r, t)| (r - t).powi(2)).sum::<f64>()
        })
        .collect();
    let squared: f64 = per_sample.iter().sum();
    Ok((squared / settings.range_samples as f64).sqrt())
}

/// The most flat throughput a passive lantern model may show: a single solve conserves power to
/// rounding, an extrapolated basis to its 1e-3 convergence tolerance.
pub const MAX_THROUGHPUT: f64 = 1.001;

/// A flat throughput a passive lantern can have, else the error that says why it cannot be trusted.
pub fn check_throughput(throughput: f64) -> Result<f64> {
    if throughput.is_finite() && (0.0..=MAX_THROUGHPUT).contains(&throughput) {
        Ok(throughput)
    } else {
        Err(DesignError::Parameter {
            name: "flat throughput".into(),
            value: throughput,
            expected: format!(
                "at most {MAX_THROUGHPUT}: a passive lantern cannot put out more light than it takes in \
                 (for a beam-propagated one: an extrapolated basis whose solves' phases differ too much; \
                 see the basis's largest_phase_change_rad)"
            ),
        })
    }
}

/// Every figure of merit of `model`; a model with more than all the light in its ports is refused.
pub fn figures_of_merit(model: &LanternModel, settings: &MeritSettings) -> Result<FiguresOfMerit> {
    let settings = settings.validated()?;
    let throughput = check_throughput(model.flat_throughput())?;
    Ok(FiguresOfMerit {
        crb_rad: cramer_rao_bound_rad(model, settings.photons),
        condition_number: condition_number(model),
        range_rms_rad: range_rms_rad(model, &settings)?,
        throughput,
    })
}
