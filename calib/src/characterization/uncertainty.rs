//! The uncertainty of a fitted row `a` of `A` and of the intensities it predicts.
//!
//! The Gauss-Newton covariance of the `2K` reals `x = (Re a, Im a)` is
//! `C = s^2 (J^T W J)^+`, `s^2 = sum_j w_j r_j^2 / (Q - (2K - 1))` (the reduced chi-square: 1 when
//! the noise model explains the residuals), the pseudo-inverse dropping the unobservable row phase
//! `J (i a) = 0`. That is the covariance of the minimum-norm gauge; the row is written in the gauge
//! of element 0 real and non-negative, `a' = a exp(-i theta)`, `theta = arg a_0`. To first order
//! `dtheta = Im(da_0 / a_0)` and `da' = exp(-i theta) (da - i a dtheta)`, so at the gauge-fixed row
//! (`a_0 = r > 0` real) `dx' = T dx` with `T = I + u g^T`, `u = (Im a, -Re a)`, `g = e_{Im a_0} / r`,
//! and the covariance written is `T C T^T`. `T` maps the phase direction `i a` to zero, so any
//! covariance that differs from `C` along it gives the same `T C T^T`; a dim element 0 makes the
//! phase of the whole row uncertain, which is what the written errors then carry.
//!
//! An intensity `|a^T f|^2` does not see the row phase: its variance is `grad^T C grad` with the
//! gradient of [`intensity_gradient`], the same in either gauge.

use faer::{Mat, Side};
use lantern_model::C64;

/// The row with its element 0 made real and non-negative (the unobservable row phase fixed).
pub(crate) fn gauge_row(row: &[C64]) -> Vec<C64> {
    let phase = C64::from_polar(1.0, -row[0].arg());
    row.iter().map(|z| z * phase).collect()
}

/// Gradient of `|a^T f|^2` with respect to `(Re a, Im a)`: `(2 Re(conj z f_k), -2 Im(conj z f_k))`,
/// `z = a^T f`.
pub fn intensity_gradient(row: &[C64], field: &[C64]) -> Vec<f64> {
    let z: C64 = row.iter().zip(field).map(|(a, f)| a * f).sum();
    let w: Vec<C64> = field.iter().map(|f| z.conj() * f).collect();
    w.iter()
        .map(|w| 2.0 * w.re)
        .chain(w.iter().map(|w| -2.0 * w.im))
        .collect()
}

/// The covariance of one fitted row.
#[derive(Debug, Clone)]
pub struct RowUncertainty {
    /// Covariance `[2K x 2K]` of `(Re a, Im a)`, row-major, in the gauge of element 0 real and
    /// non-negative (infinite if element 0 is exactly zero, where that gauge is undefined, or if
    /// the probes leave a direction of the row undetermined).
    pub covariance: Vec<f64>,
    /// `s^2`, the weighted residual sum of squares over its degrees of freedom.
    pub reduced_chi_square: f64,
}

impl RowUncertainty {
    /// From the gauge-fixed `row`, the weighted Jacobian `J` `[Q x 2K]` of its residuals and
    /// their weighted sum of squares.
    pub(crate) fn new(row: &[C64], jacobian: &Mat<f64>, weighted_rss: f64) -> Self {
        let k = row.len();
        let dim = 2 * k;
        let dof = jacobian.nrows().saturating_sub(dim - 1).max(1);
        let reduced_chi_square = weighted_rss / dof as f64;
        let normal = jacobian.transpose() * jacobian;
        let Ok(evd) = normal.self_adjoint_eigen(Side::Lower) else {
            return Self {
                covariance: vec![f64::NAN; dim * dim],
                reduced_chi_square,
            };
        };
        let (v, s) = (evd.U(), evd.S());
        let largest = (0..dim).map(|i| s[i]).fold(0.0, f64::max);
        // Eigenvalues ascending: the smallest is the row-phase gauge. Another at round-off level is
        // a direction the probes do not determine, whose variance is infinite.
        let minimum_norm = Mat::<f64>::from_fn(dim, dim, |a, b| {
            (1..dim).map(|i| v[(a, i)] * v[(b, i)] / s[i]).sum::<f64>() * reduced_chi_square
        });
        let r = row[0].re;
        let undetermined = dim > 1 && s[1] <= 1e-13 * largest;
        if undetermined || r.partial_cmp(&0.0) != Some(std::cmp::Ordering::Greater) {
            return Self {
                covariance: vec![f64::INFINITY; dim * dim],
                reduced_chi_square,
            };
        }
        let u: Vec<f64> = row.iter().map(|z| z.im).chain(row.iter().map(|z| -z.re)).collect();
        let m = k; // the index of Im a_0
        let c = &minimum_norm;
        let covariance = (0..dim * dim)
            .map(|i| {
                let (a, b) = (i / dim, i % dim);
                c[(a, b)] + (u[a] * c[(m, b)] + c[(a, m)] * u[b]) / r + u[a] * u[b] * c[(m, m)] / (r * r)
            })
            .collect();
        Self {
            covariance,
            reduced_chi_square,
        }
    }

    /// `sqrt(var Re a_k + var Im a_k)` of each element.
    pub fn element_sigmas(&self) -> Vec<f64> {
        let dim = (self.covariance.len() as f64).sqrt() as usize;
        let k = dim / 2;
        (0..k)
            .map(|e| (self.covariance[e * dim + e] + self.covariance[(k + e) * dim + k + e]).sqrt())
            .collect()
    }

    /// Standard deviation of the predicted intensity `|a^T f|^2` of a field `f`.
    pub fn intensity_sigma(&self, row: &[C64], field: &[C64]) -> f64 {
        let g = intensity_gradient(row, field);
        let dim = g.len();
        let variance: f64 = (0..dim)
            .map(|a| g[a] * (0..dim).map(|b| self.covariance[a * dim + b] * g[b]).sum::<f64>())
            .sum();
        variance.max(0.0).sqrt()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row() -> Vec<C64> {
        (0..4)
            .map(|k| C64::new((k as f64 * 0.7).cos() + 0.3, (k as f64 * 1.3).sin()))
            .collect()
    }

    #[test]
    fn intensity_gradient_matches_central_differences() {
        let (a, f) = (
            row(),
            vec![
                C64::new(0.4, -0.2),
                C64::new(1.0, 0.5),
                C64::new(-0.3, 0.8),
                C64::new(0.1, 0.1),
            ],
        );
        let y = |a: &[C64]| a.iter().zip(&f).map(|(a, f)| a * f).sum::<C64>().norm_sqr();
        let g = intensity_gradient(&a, &f);
        let h = 1e-6;
        for c in 0..8 {
            let step = if c < 4 { C64::new(h, 0.0) } else { C64::new(0.0, h) };
            let (mut plus, mut minus) = (a.clone(), a.clone());
            plus[c % 4] += step;
            minus[c % 4] -= step;
            let fd = (y(&plus) - y(&minus)) / (2.0 * h);
            assert!((fd - g[c]).abs() < 1e-8, "{c}: {fd} vs {}", g[c]);
        }
    }

    /// `T` is the derivative of the gauge fixing: for a small perturbation `d`,
    /// `gauge(a' + d) - a' = T d` to second order, and `T` annihilates the phase direction.
    /// The covariance written is `T C T^T`: with a Jacobian whose normal matrix is the projector
    /// off the phase direction `p` (so `C = I - p p^T`), it is `T T^T`.
    #[test]
    fn written_covariance_is_the_gauge_fixings_image() {
        let a = gauge_row(&row());
        let k = a.len();
        let (r, dim) = (a[0].re, 2 * k);
        let u: Vec<f64> = a.iter().map(|z| z.im).chain(a.iter().map(|z| -z.re)).collect();
        let t = |d: &[f64]| -> Vec<f64> { (0..dim).map(|i| d[i] + u[i] * d[k] / r).collect() };
        let d: Vec<f64> = (0..dim).map(|i| 1e-6 * ((i as f64) * 0.37 + 0.1).sin()).collect();
        let perturbed: Vec<C64> = (0..k).map(|e| a[e] + C64::new(d[e], d[k + e])).collect();
        let fixed = gauge_row(&perturbed);
        let moved = (0..k)
            .map(|e| fixed[e].re - a[e].re)
            .chain((0..k).map(|e| fixed[e].im - a[e].im));
        for (m, t) in moved.zip(t(&d)) {
            assert!((m - t).abs() < 1e-11, "{m} vs {t}");
        }
        let phase: Vec<f64> = a.iter().map(|z| -z.im).chain(a.iter().map(|z| z.re)).collect();
        assert!(t(&phase).iter().all(|v| v.abs() < 1e-15));
        let norm = phase.iter().map(|v| v * v).sum::<f64>().sqrt();
        let p: Vec<f64> = phase.iter().map(|v| v / norm).collect();
        let unit = |c: usize| (0..dim).map(|i| f64::from(u8::from(i == c))).collect::<Vec<f64>>();
        // Seven rows more than the observable 2K - 1 and a residual sum of squares of 7: s^2 = 1.
        let jacobian = Mat::<f64>::from_fn(
            dim + 6,
            dim,
            |i, j| {
                if i < dim { unit(i)[j] - p[i] * p[j] } else { 0.0 }
            },
        );
        let uncertainty = RowUncertainty::new(&a, &jacobian, 7.0);
        let columns: Vec<Vec<f64>> = (0..dim).map(|c| t(&unit(c))).collect();
        for i in 0..dim {
            for j in 0..dim {
                let want: f64 = columns.iter().map(|col| col[i] * col[j]).sum();
                let got = uncertainty.covariance[i * dim + j];
                assert!((got - want).abs() < 1e-12, "({i}, {j}): {got} vs {want}");
            }
        }
        // Element 0 stays real: its imaginary part has no variance.
        assert!(uncertainty.covariance[k * dim + k].abs() < 1e-15);
    }
}
