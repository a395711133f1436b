//! The paper's cross-term system (its eqs. for `c_j` and `X^p`), for `N` ports and `K`
//! fitting-basis elements (the paper's `K = N`). The basis probes give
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
use crate::error::{CalibError, Result};

/// The cross-term least squares of every port, sharing the port-independent design.
pub(crate) struct CrossTermSystem {
    ports: usize,
    /// `K`, the fitting-basis elements.
    k: usize,
    /// `|A_pk|`, `[N x K]`.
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
        let (ports, k) = (probes.ports(), probes.elements());
        let basis = probes.basis_probes(origin)?;
        let needed = k * k;
        if probes.len() < needed {
            return Err(CalibError::TooFewProbes {
                origin: origin.into(),
                probes: probes.len(),
                elements: k,
                needed,
                why: "the paper's cross-term system (K basis probes and K (K - 1) queries)".into(),
            });
        }
        let mut magnitudes = vec![0.0; ports * k];
        for (e, &j) in basis.iter().enumerate() {
            let f2 = probes.field(j)[e].norm_sqr();
            for p in 0..ports {
                magnitudes[p * k + e] = (probes.intensities()[j * ports + p] / f2).max(0.0).sqrt();
            }
        }
        let queries: Vec<usize> = (0..probes.len()).filter(|j| !basis.contains(j)).collect();
        let pairs = pairs(k);
        let psi = Mat::<f64>::from_fn(queries.len(), 2 * pairs.len(), |r, c| {
            let f = probes.field(queries[r]);
            let (l, m) = pairs[c / 2];
            let z = f[l].conj() * f[m];
            if c % 2 == 0 { 2.0 * z.re } else { 2.0 * z.im }
        });
        let cross = Mat::<f64>::from_fn(queries.len(), ports, |r, p| {
            let f = probes.field(queries[r]);
            let diagonal: f64 = (0..k).map(|e| magnitudes[p * k + e].powi(2) * f[e].norm_sqr()).sum();
            probes.intensities()[queries[r] * ports + p] - diagonal
        });
        let gram = psi.transpose() * &psi;
        require_full_rank(origin, &gram, "the cross-term design of the queries")?;
        Ok(Self {
            ports,
            k,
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
        let k = self.k;
        let scale: Vec<f64> = pairs(k)
            .into_iter()
            .flat_map(|(l, m)| {
                let s = self.magnitudes[p * k + l] * self.magnitudes[p * k + m];
                [s, s]
            })
            .collect();
        let normal = Mat::from_fn(scale.len(), scale.len(), |a, b| scale[a] * self.gram[(a, b)] * scale[b]);
        let rhs = Col::from_fn(scale.len(), |a| scale[a] * self.rhs[(a, p)]);
        (normal, rhs)
    }

    /// Row `p` of `A` from its `(cos, sin)` of the phase differences.
    pub(crate) fn row(&self, p: usize, cos_sin: &[f64]) -> Vec<C64> {
        let k = self.k;
        // Pair (0, e) is the (e - 1)-th pair.
        (0..k)
            .map(|e| {
                let phase = if e == 0 {
                    0.0
                } else {
                    -cos_sin[2 * (e - 1) + 1].atan2(cos_sin[2 * (e - 1)])
                };
                C64::from_polar(self.magnitudes[p * k + e], phase)
            })
            .collect()
    }

    /// The paper's solver: least squares of every port. With `D = Psi diag(s)`, the solution is
    /// `d = e / s` for `e` the least-squares solution of `Psi e = c`, so one QR factorisation of
    /// `Psi` serves all ports (a pair with `s = 0` has a dark element; its phase is irrelevant).
    pub(crate) fn solve_rows(&self) -> Vec<Vec<C64>> {
        let e = self.psi.qr().solve_lstsq(&self.cross);
        let k = self.k;
        (0..self.ports)
            .into_par_iter()
            .map(|p| {
                let cos_sin: Vec<f64> = pairs(k)
                    .into_iter()
                    .enumerate()
                    .flat_map(|(i, (l, m))| {
                        let s = self.magnitudes[p * k + l] * self.magnitudes[p * k + m];
                        let scaled = |v: f64| if s > 0.0 { v / s } else { 0.0 };
                        [scaled(e[(2 * i, p)]), scaled(e[(2 * i + 1, p)])]
                    })
                    .collect();
                self.row(p, &cos_sin)
            })
            .collect()
    }

    /// Number of ports.
    pub(crate) fn ports(&self) -> usize {
        self.ports
    }
}
