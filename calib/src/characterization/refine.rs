//! Maximum-likelihood refinement of one row `a` (`K` elements) of `A`: the weighted least
//! squares `min sum_j w_j (|a^T f_j|^2 - y_j)^2` over the `2K` reals `(Re a, Im a)`, by
//! Levenberg-Marquardt. With `z_j = a^T f_j` the Jacobian is
//! `dr_j / dRe a_k = 2 Re(conj z_j f_jk)`, `dr_j / dIm a_k = -2 Im(conj z_j f_jk)` (the real and
//! imaginary parts of the Wirtinger gradient `2 z_j conj f_jk`, [`lantern_model::propagation`]).
//! Under read noise every weight is 1 (the Gaussian likelihood); under photon noise the weights are
//! the inverse variances at the model's intensities ([`NoiseModel`]), refitted until they stop
//! changing: iteratively reweighted least squares, whose fixed point solves the likelihood's score
//! equations `sum_j (y_j - mu_j) / var_j dmu_j / da = 0` (for Poisson counts, the exact maximum
//! likelihood). The row phase is unobservable, `J (i a) = 0`, which the damping keeps out of the
//! steps; the row is returned with element 0 real and non-negative ([`super::uncertainty`] gives
//! its covariance in that gauge).

use faer::linalg::solvers::Solve;
use faer::{Mat, Side};
use lantern_model::C64;

use super::noise_model::NoiseModel;
use super::uncertainty::{RowUncertainty, gauge_row, intensity_gradient};

/// Levenberg-Marquardt iterations at most.
const MAX_ITERATIONS: usize = 200;
/// Reweightings at most under photon noise.
const MAX_REWEIGHTINGS: usize = 20;
/// Reweighting stops when no weight moves by more than this, relative.
const REWEIGHT_TOLERANCE: f64 = 1e-6;

/// A refined row and its statistics.
#[derive(Debug, Clone)]
pub(crate) struct RowFit {
    /// The row, element 0 real and non-negative.
    pub row: Vec<C64>,
    pub uncertainty: RowUncertainty,
    /// Root-mean-square intensity residual (unweighted).
    pub residual_rms: f64,
}

/// Model intensities `|a^T f_j|^2` of every probe.
fn model_intensities(row: &[C64], fields: &[C64]) -> Vec<f64> {
    fields
        .chunks_exact(row.len())
        .map(|f| row.iter().zip(f).map(|(a, f)| a * f).sum::<C64>().norm_sqr())
        .collect()
}

/// Weighted residuals `sqrt(w_j) (|a^T f_j|^2 - y_j)`.
fn residuals(row: &[C64], fields: &[C64], y: &[f64], sqrt_w: &[f64]) -> Vec<f64> {
    model_intensities(row, fields)
        .iter()
        .zip(y)
        .zip(sqrt_w)
        .map(|((m, y), s)| s * (m - y))
        .collect()
}

fn cost(r: &[f64]) -> f64 {
    r.iter().map(|r| r * r).sum()
}

/// Jacobian `[Q x 2K]` of the weighted residuals at `row`.
pub(crate) fn jacobian(row: &[C64], fields: &[C64], sqrt_w: &[f64]) -> Mat<f64> {
    let k = row.len();
    let rows: Vec<Vec<f64>> = fields.chunks_exact(k).map(|f| intensity_gradient(row, f)).collect();
    Mat::from_fn(rows.len(), 2 * k, |j, c| sqrt_w[j] * rows[j][c])
}

/// Levenberg-Marquardt on the weighted least squares from `start`.
fn levenberg_marquardt(start: &[C64], fields: &[C64], y: &[f64], sqrt_w: &[f64]) -> Vec<C64> {
    let k = start.len();
    let mut row = start.to_vec();
    let mut r = residuals(&row, fields, y, sqrt_w);
    let mut current = cost(&r);
    let mut damping = 1e-3;
    for _ in 0..MAX_ITERATIONS {
        let j = jacobian(&row, fields, sqrt_w);
        let normal = j.transpose() * &j;
        let gradient = j.transpose() * faer::ColRef::from_slice(&r);
        let mean_diagonal = (0..2 * k).map(|a| normal[(a, a)]).sum::<f64>() / (2 * k) as f64;
        let mut improved = false;
        while damping < 1e12 {
            let mut damped = normal.clone();
            for a in 0..2 * k {
                damped[(a, a)] += damping * (normal[(a, a)] + 1e-12 * mean_diagonal);
            }
            let Ok(llt) = damped.llt(Side::Lower) else {
                damping *= 10.0;
                continue;
            };
            let step = llt.solve(&gradient);
            let trial: Vec<C64> = (0..k).map(|e| row[e] - C64::new(step[e], step[k + e])).collect();
            let r_trial = residuals(&trial, fields, y, sqrt_w);
            let trial_cost = cost(&r_trial);
            if trial_cost < current {
                let reduction = (current - trial_cost) / current.max(f64::MIN_POSITIVE);
                row = trial;
                r = r_trial;
                current = trial_cost;
                damping = (damping / 3.0).max(1e-12);
                improved = reduction > 1e-15;
                break;
            }
            damping *= 4.0;
        }
        if !improved {
            break;
        }
    }
    row
}

/// Refines `start` on the probes `fields` `[Q x K]` and this port's intensities `y` `[Q]` under
/// `noise` (`mean_intensity`: the mean of all measured intensities, the read noise's scale).
/// With `iterate` false only the statistics at `start` are computed.
pub(crate) fn refine_row(
    start: &[C64],
    fields: &[C64],
    y: &[f64],
    noise: &NoiseModel,
    mean_intensity: f64,
    iterate: bool,
) -> RowFit {
    let mut row = start.to_vec();
    let mut weights = noise.weights(&model_intensities(&row, fields), mean_intensity);
    if iterate {
        for _ in 0..MAX_REWEIGHTINGS {
            let sqrt_w: Vec<f64> = weights.iter().map(|w| w.sqrt()).collect();
            row = levenberg_marquardt(&row, fields, y, &sqrt_w);
            if !noise.is_heteroscedastic() {
                break;
            }
            let next = noise.weights(&model_intensities(&row, fields), mean_intensity);
            let change = next
                .iter()
                .zip(&weights)
                .map(|(a, b)| ((a - b) / b).abs())
                .fold(0.0, f64::max);
            weights = next;
            if change <= REWEIGHT_TOLERANCE {
                break;
            }
        }
    }
    let row = gauge_row(&row);
    let sqrt_w: Vec<f64> = weights.iter().map(|w| w.sqrt()).collect();
    let weighted = residuals(&row, fields, y, &sqrt_w);
    let unweighted = residuals(&row, fields, y, &vec![1.0; y.len()]);
    RowFit {
        uncertainty: RowUncertainty::new(&row, &jacobian(&row, fields, &sqrt_w), cost(&weighted)),
        residual_rms: (cost(&unweighted) / y.len() as f64).sqrt(),
        row,
    }
}
