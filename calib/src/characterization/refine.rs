//! Maximum-likelihood refinement of one row `a` of `A` under Gaussian read noise: the
//! least squares `min sum_j (|a^T f_j|^2 - y_j)^2` over the `2N` reals `(Re a, Im a)`, by
//! Levenberg-Marquardt. With `z_j = a^T f_j` the Jacobian is
//! `dr_j / dRe a_k = 2 Re(conj z_j f_jk)`, `dr_j / dIm a_k = -2 Im(conj z_j f_jk)` (the real and
//! imaginary parts of the Wirtinger gradient `2 z_j conj f_jk`, [`lantern_model::propagation`]).
//! The row phase is unobservable: `J (i a) = 0`, which the damping keeps out of the steps and the
//! pseudo-inverse keeps out of the covariance `sigma^2 (J^T J)^+`,
//! `sigma^2 = RSS / (Q - (2N - 1))`.

use faer::linalg::solvers::Solve;
use faer::{Mat, Side};
use lantern_model::C64;

/// Iterations at most.
const MAX_ITERATIONS: usize = 200;

/// A refined row and its statistics.
#[derive(Debug, Clone)]
pub(crate) struct RowFit {
    pub row: Vec<C64>,
    /// Standard deviation of each element, `sqrt(var Re + var Im)`.
    pub sigma: Vec<f64>,
    /// Root-mean-square intensity residual.
    pub residual_rms: f64,
}

/// Residuals `|a^T f_j|^2 - y_j`.
fn residuals(row: &[C64], fields: &[C64], y: &[f64]) -> Vec<f64> {
    let n = row.len();
    fields
        .chunks_exact(n)
        .zip(y)
        .map(|(f, y)| row.iter().zip(f).map(|(a, f)| a * f).sum::<C64>().norm_sqr() - y)
        .collect()
}

fn cost(r: &[f64]) -> f64 {
    r.iter().map(|r| r * r).sum()
}

/// Jacobian `[Q x 2N]` of the residuals at `row`.
fn jacobian(row: &[C64], fields: &[C64]) -> Mat<f64> {
    let n = row.len();
    let z: Vec<C64> = fields
        .chunks_exact(n)
        .map(|f| row.iter().zip(f).map(|(a, f)| a * f).sum())
        .collect();
    Mat::from_fn(z.len(), 2 * n, |j, c| {
        let w = z[j].conj() * fields[j * n + c % n];
        if c < n { 2.0 * w.re } else { -2.0 * w.im }
    })
}

/// Refines `start` on the probes `fields` `[Q x N]` and this port's intensities `y` `[Q]`.
/// With `iterate` false only the statistics at `start` are computed.
pub(crate) fn refine_row(start: &[C64], fields: &[C64], y: &[f64], iterate: bool) -> RowFit {
    let n = start.len();
    let mut row = start.to_vec();
    let mut r = residuals(&row, fields, y);
    let mut current = cost(&r);
    let mut damping = 1e-3;
    for _ in 0..if iterate { MAX_ITERATIONS } else { 0 } {
        let j = jacobian(&row, fields);
        let normal = j.transpose() * &j;
        let gradient = j.transpose() * faer::ColRef::from_slice(&r);
        let mut improved = false;
        while damping < 1e12 {
            let mut damped = normal.clone();
            let mean_diagonal = (0..2 * n).map(|a| normal[(a, a)]).sum::<f64>() / (2 * n) as f64;
            for a in 0..2 * n {
                damped[(a, a)] += damping * (normal[(a, a)] + 1e-12 * mean_diagonal);
            }
            let Ok(llt) = damped.llt(Side::Lower) else {
                damping *= 10.0;
                continue;
            };
            let step = llt.solve(&gradient);
            let trial: Vec<C64> = (0..n).map(|k| row[k] - C64::new(step[k], step[n + k])).collect();
            let r_trial = residuals(&trial, fields, y);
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
    let q = y.len();
    RowFit {
        sigma: row_sigma(&row, fields, current, q),
        residual_rms: (current / q as f64).sqrt(),
        row,
    }
}

/// Per-element standard deviations from `sigma^2 (J^T J)^+`, the gauge direction dropped.
fn row_sigma(row: &[C64], fields: &[C64], rss: f64, q: usize) -> Vec<f64> {
    let n = row.len();
    let dof = q.saturating_sub(2 * n - 1).max(1);
    let variance = rss / dof as f64;
    let j = jacobian(row, fields);
    let normal = j.transpose() * &j;
    let Ok(evd) = normal.self_adjoint_eigen(Side::Lower) else {
        return vec![f64::NAN; n];
    };
    let (u, s) = (evd.U(), evd.S());
    let largest = (0..2 * n).map(|i| s[i]).fold(0.0, f64::max);
    // Eigenvalues ascending: the smallest is the row-phase gauge, as are any at round-off level.
    let diagonal: Vec<f64> = (0..2 * n)
        .map(|a| {
            (1..2 * n)
                .filter(|&i| s[i] > 1e-13 * largest)
                .map(|i| u[(a, i)] * u[(a, i)] / s[i])
                .sum::<f64>()
                * variance
        })
        .collect();
    (0..n).map(|k| (diagonal[k] + diagonal[n + k]).sqrt()).collect()
}
