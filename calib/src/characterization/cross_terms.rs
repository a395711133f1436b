//! The paper's cross-term system (its eqs. for `c_j` and `X^p`). The basis probes give
//! `|A_pk|^2 = y_{b_k p} / |f_{b_k k}|^2`; the diagonal term `sum_k |A_pk|^2 |f_jk|^2` is then
//! known, and the cross term of every query is linear in the cosines and sines of the phase
//! differences `Delta_lm = Phi_pl - Phi_pm` (`l < m`):
//!
//! `c_j = y_jp - sum_k |A_pk|^2 |f_jk|^2
//!      = sum_{l<m} 2 |A_pl| |A_pm| [Re(conj f_jl f_jm) cos Delta_lm + Im(conj f_jl f_jm) sin Delta_lm]`.
//!
//! The `paper` solver takes the least-squares `(cos, sin)` and the phases from the pairs with
//! element 0, `Phi_p0 = 0`, `Phi_pk = -atan2(sin Delta_0k, cos Delta_0k)` (atan2 is the paper's
//! `sign(sin) acos(cos)` made robust to pairs off the unit circle).

use faer::linalg::solvers::SolveLstsq;
use faer::{Col, Mat};
use lantern_model::C64;
use rayon::prelude::*;

use super::lifted::{pairs, require_full_rank};
use super::probes::ProbeSet;
use crate::error::Result;

/// The cross-term least squares of every port, sharing the port-independent design.
pub(crate) struct CrossTermSystem {
    n: usize,
    /// `|A_pk|`, `[N x N]`.
    magnitudes: Vec<f64>,
    /// The unscaled design `Psi_j = (2 Re(conj f_l f_m), 2 Im(conj f_l f_m))` of the queries.
    psi: Mat<f64>,
    /// Cross terms `c_j` of the queries, one column a port.
    cross: Mat<f64>,
    /// `Psi^T Psi`.
    gram: Mat<f64>,
    /// `Psi^T c^p`, one column a port.
    rhs: Mat<f64>,
}

impl CrossTermSystem {
    pub(crate) fn new(origin: &str, probes: &ProbeSet) -> Result<Self> {
        let n = probes.n();
        let basis = probes.basis_probes(origin)?;
        let mut magnitudes = vec![0.0; n * n];
        for (k, &j) in basis.iter().enumerate() {
            let f2 = probes.field(j)[k].norm_sqr();
            for p in 0..n {
                magnitudes[p * n + k] = (probes.intensities()[j * n + p] / f2).max(0.0).sqrt();
            }
        }
        let queries: Vec<usize> = (0..probes.len()).filter(|j| !basis.contains(j)).collect();
        let pairs = pairs(n);
        let psi = Mat::<f64>::from_fn(queries.len(), 2 * pairs.len(), |r, c| {
            let f = probes.field(queries[r]);
            let (l, m) = pairs[c / 2];
            let z = f[l].conj() * f[m];
            if c % 2 == 0 { 2.0 * z.re } else { 2.0 * z.im }
        });
        let cross = Mat::<f64>::from_fn(queries.len(), n, |r, p| {
            let f = probes.field(queries[r]);
            let diagonal: f64 = (0..n).map(|k| magnitudes[p * n + k].powi(2) * f[k].norm_sqr()).sum();
            probes.intensities()[queries[r] * n + p] - diagonal
        });
        let gram = psi.transpose() * &psi;
        require_full_rank(origin, &gram, "the cross-term design of the queries")?;
        Ok(Self {
            n,
            magnitudes,
            gram,
            rhs: psi.transpose() * &cross,
            psi,
            cross,
        })
    }

    /// Normal equations of port `p`, `D^T D` and `D^T c` with `D = Psi diag(s)`,
    /// `s = |A_pl| |A_pm|` for both the cosine and the sine of pair `(l, m)`.
    pub(crate) fn normal_equations(&self, p: usize) -> (Mat<f64>, Col<f64>) {
        let n = self.n;
        let scale: Vec<f64> = pairs(n)
            .into_iter()
            .flat_map(|(l, m)| {
                let s = self.magnitudes[p * n + l] * self.magnitudes[p * n + m];
                [s, s]
            })
            .collect();
        let normal = Mat::from_fn(scale.len(), scale.len(), |a, b| scale[a] * self.gram[(a, b)] * scale[b]);
        let rhs = Col::from_fn(scale.len(), |a| scale[a] * self.rhs[(a, p)]);
        (normal, rhs)
    }

    /// Row `p` of `A` from its `(cos, sin)` of the phase differences.
    pub(crate) fn row(&self, p: usize, cos_sin: &[f64]) -> Vec<C64> {
        let n = self.n;
        // Pair (0, k) is the (k - 1)-th pair.
        (0..n)
            .map(|k| {
                let phase = if k == 0 {
                    0.0
                } else {
                    -cos_sin[2 * (k - 1) + 1].atan2(cos_sin[2 * (k - 1)])
                };
                C64::from_polar(self.magnitudes[p * n + k], phase)
            })
            .collect()
    }

    /// The paper's solver: least squares of every port. With `D = Psi diag(s)`, the solution is
    /// `d = e / s` for `e` the least-squares solution of `Psi e = c`, so one QR factorisation of
    /// `Psi` serves all ports (a pair with `s = 0` has a dark element; its phase is irrelevant).
    pub(crate) fn solve_rows(&self) -> Vec<Vec<C64>> {
        let e = self.psi.qr().solve_lstsq(&self.cross);
        let n = self.n;
        (0..n)
            .into_par_iter()
            .map(|p| {
                let cos_sin: Vec<f64> = pairs(n)
                    .into_iter()
                    .enumerate()
                    .flat_map(|(i, (l, m))| {
                        let s = self.magnitudes[p * n + l] * self.magnitudes[p * n + m];
                        let scaled = |v: f64| if s > 0.0 { v / s } else { 0.0 };
                        [scaled(e[(2 * i, p)]), scaled(e[(2 * i + 1, p)])]
                    })
                    .collect();
                self.row(p, &cos_sin)
            })
            .collect()
    }

    /// Number of ports.
    pub(crate) fn n(&self) -> usize {
        self.n
    }
}
