//! The lifted solver: per port, `y_j = |a^T f_j|^2 = f_j^H X f_j` is linear in the Hermitian
//! rank-one matrix `X = conj(a) a^T`. `X` is fitted by least squares to all probes (diagonal
//! included), constrained to be positive semidefinite, and `a` is read from its leading
//! eigenpair, `a = sqrt(lambda) conj(v)`.
//!
//! `X` is held as `L^2` reals `x = (X_kk, sqrt2 Re X_lm, sqrt2 Im X_lm)` (pairs `l < m`), an
//! isometry to the Frobenius norm, so that the projection on the PSD cone (clamping negative
//! eigenvalues) is the Euclidean projection of `x`. The design matrix depends on the fields only,
//! so its Gram matrix and Cholesky factor are shared by all ports. The PSD-constrained least
//! squares is solved by accelerated projected gradient (FISTA), started from the projection of the
//! unconstrained solution (by QR, exact on noise-free data).
//!
//! The lifted unknowns grow as `K^2`, and its design's eigenvalues as the fourth power of the
//! fields: with fewer probes than `K^2` or directions the probes barely excite (a large fitting
//! basis), the fit is made on the `L` leading principal directions of the probe fields (`F = U S V^H`, reduced fields `h_j = f_j^T V_L`, `y_j = |h_j b|^2` with `b = V_L^H a`)
//! and the row lifted back as `a = V_L b`; the weakest directions start at zero, for the
//! refinement to fit.

use faer::linalg::solvers::SolveLstsq;
use faer::{Col, Mat, Side};
use lantern_model::C64;
use rayon::prelude::*;

use super::probes::ProbeSet;
use crate::error::{CalibError, Result};

const SQRT2: f64 = std::f64::consts::SQRT_2;

/// Pairs `(l, m)`, `l < m`, in the order of the lifted unknowns.
pub(crate) fn pairs(n: usize) -> Vec<(usize, usize)> {
    (0..n).flat_map(|l| (l + 1..n).map(move |m| (l, m))).collect()
}

/// The port-independent lifted least-squares system: Gram matrix, its factor, and `Phi^T y_p`.
pub(crate) struct LiftedSystem {
    /// `L`, the lifted elements.
    n: usize,
    ports: usize,
    /// `V_L` `[K x L]`, the principal directions fitted, when `L < K`.
    directions: Option<Mat<C64>>,
    gram: Mat<f64>,
    largest_eigenvalue: f64,
    /// `Phi^T Y` `[N^2 x N]`, one column a port.
    rhs: Mat<f64>,
    /// Unconstrained least-squares solutions `[N^2 x N]` (by QR of `Phi`, one column a port).
    unconstrained: Mat<f64>,
}

impl LiftedSystem {
    /// Builds the design `Phi` `[Q x L^2]` on the leading `L` principal directions of the fields
    /// (all `K` when `Q >= K^2`), checks its rank, and solves the unconstrained least squares of
    /// every port by one QR factorisation of `Phi`.
    pub(crate) fn new(origin: &str, probes: &ProbeSet) -> Result<Self> {
        let (q, k, ports) = (probes.len(), probes.elements(), probes.ports());
        let f = Mat::<C64>::from_fn(q, k, |j, c| probes.field(j)[c]);
        let svd = f
            .thin_svd()
            .map_err(|e| CalibError::Solver(format!("SVD of the probe fields: {e:?}")))?;
        let singular: Vec<f64> = (0..k).map(|i| svd.S()[i].re).collect();
        let n = lifted_elements(q, &singular);
        let directions = (n < k).then(|| svd.V().subcols(0, n).to_owned());
        let reduced: Vec<C64> = match &directions {
            None => probes.fields().to_vec(),
            Some(v) => (0..q)
                .flat_map(|j| {
                    let f = probes.field(j);
                    (0..n).map(move |c| (0..k).map(|i| f[i] * v[(i, c)]).sum())
                })
                .collect(),
        };
        let field = |j: usize| &reduced[j * n..(j + 1) * n];
        let pairs = pairs(n);
        let phi = Mat::<f64>::from_fn(q, n * n, |j, c| {
            let f = field(j);
            if c < n {
                f[c].norm_sqr()
            } else {
                let (l, m) = pairs[(c - n) / 2];
                let z = f[l].conj() * f[m];
                if (c - n) % 2 == 0 { SQRT2 * z.re } else { -SQRT2 * z.im }
            }
        });
        let y = Mat::<f64>::from_fn(q, ports, |j, p| probes.intensities()[j * ports + p]);
        let gram = phi.transpose() * &phi;
        let rhs = phi.transpose() * &y;
        let largest = require_full_rank(origin, &gram, "the lifted probe design (fields outer products)")?;
        Ok(Self {
            n,
            ports,
            directions,
            gram,
            largest_eigenvalue: largest,
            rhs,
            unconstrained: phi.qr().solve_lstsq(&y),
        })
    }

    /// PSD-constrained least-squares `X` of port `p` by at most `iterations` FISTA steps.
    fn constrained(&self, p: usize, iterations: usize) -> Mat<C64> {
        let b = self.rhs.col(p);
        let step = 1.0 / self.largest_eigenvalue;
        let mut x = to_vector(&project_psd(&to_hermitian(
            &self.unconstrained.col(p).to_owned(),
            self.n,
        )));
        let mut previous = x.clone();
        let mut t = 1.0f64;
        for _ in 0..iterations {
            let t_next = 0.5 * (1.0 + (1.0 + 4.0 * t * t).sqrt());
            let momentum = (t - 1.0) / t_next;
            let z = &x + (&x - &previous) * momentum;
            let gradient = &self.gram * &z - b;
            let next = to_vector(&project_psd(&to_hermitian(&(&z - gradient * step), self.n)));
            let change = (&next - &x).norm_l2();
            previous = std::mem::replace(&mut x, next);
            t = t_next;
            if change <= TOLERANCE * x.norm_l2() {
                break;
            }
        }
        to_hermitian(&x, self.n)
    }

    /// Rows `a_p` from the leading eigenpair of each port's PSD-constrained fit, converged, or
    /// (`as_start`) stopped early where a refinement follows, which needs only its basin.
    /// Rows in the full basis: `a = V_L b` where a subspace was fitted.
    pub(crate) fn solve_rows(&self, as_start: bool) -> Vec<Vec<C64>> {
        let iterations = if as_start { START_ITERATIONS } else { MAX_ITERATIONS };
        (0..self.ports)
            .into_par_iter()
            .map(|p| {
                let b = leading_row(&self.constrained(p, iterations));
                match &self.directions {
                    None => b,
                    Some(v) => (0..v.nrows())
                        .map(|i| (0..self.n).map(|c| v[(i, c)] * b[c]).sum())
                        .collect(),
                }
            })
            .collect()
    }
}

/// Elements `L` of the lifted fit from the fields' singular values (descending): all `K` when
/// the `K^2` lifted unknowns are determined by the `Q` probes and every direction holds at least
/// [`LIFTED_DIRECTION_FLOOR`] of the leading one, else the leading directions that do, at most
/// `floor(sqrt(Q / 2))` (twice as many probes as lifted unknowns).
pub(crate) fn lifted_elements(probes: usize, singular_values: &[f64]) -> usize {
    let k = singular_values.len();
    let strong = singular_values
        .iter()
        .take_while(|&&s| s >= LIFTED_DIRECTION_FLOOR * singular_values[0])
        .count();
    if strong == k && k * k <= probes {
        k
    } else {
        strong.min((probes / 2).isqrt()).max(1)
    }
}

/// The weakest principal direction of the fields the lifted start fits, relative to the
/// strongest: its lifted design's eigenvalues scale as the fourth power, so the start's condition
/// number stays below 1e8.
const LIFTED_DIRECTION_FLOOR: f64 = 1e-2;

/// Checks that a Gram matrix is full rank (eigenvalue ratio above `1e-15`); returns its largest
/// eigenvalue.
pub(crate) fn require_full_rank(origin: &str, gram: &Mat<f64>, what: &str) -> Result<f64> {
    let eigenvalues = gram
        .self_adjoint_eigenvalues(Side::Lower)
        .map_err(|e| CalibError::Solver(format!("eigenvalues of {what}: {e:?}")))?;
    let largest = eigenvalues.iter().copied().fold(0.0, f64::max);
    let smallest = eigenvalues.iter().copied().fold(f64::INFINITY, f64::min);
    let ratio = smallest / largest;
    if ratio.is_nan() || ratio <= 1e-15 {
        return Err(CalibError::RankDeficient {
            origin: origin.into(),
            what: what.into(),
            ratio,
        });
    }
    Ok(largest)
}

/// FISTA iterations at most per port.
const MAX_ITERATIONS: usize = 300;
/// FISTA iterations at most for a start of the refinement.
const START_ITERATIONS: usize = 25;
/// FISTA stops when a step changes `x` by less than this, relative.
const TOLERANCE: f64 = 1e-8;

/// `X` from its lifted coordinates.
fn to_hermitian(x: &Col<f64>, n: usize) -> Mat<C64> {
    let mut h = Mat::<C64>::zeros(n, n);
    for k in 0..n {
        h[(k, k)] = C64::new(x[k], 0.0);
    }
    for (i, (l, m)) in pairs(n).into_iter().enumerate() {
        let z = C64::new(x[n + 2 * i], x[n + 2 * i + 1]) / SQRT2;
        h[(l, m)] = z;
        h[(m, l)] = z.conj();
    }
    h
}

/// Lifted coordinates of a Hermitian `X`.
fn to_vector(h: &Mat<C64>) -> Col<f64> {
    let n = h.nrows();
    let mut x = Col::<f64>::zeros(n * n);
    for k in 0..n {
        x[k] = h[(k, k)].re;
    }
    for (i, (l, m)) in pairs(n).into_iter().enumerate() {
        x[n + 2 * i] = SQRT2 * h[(l, m)].re;
        x[n + 2 * i + 1] = SQRT2 * h[(l, m)].im;
    }
    x
}

/// Eigenpairs of a Hermitian matrix, eigenvalues ascending.
fn eigen(h: &Mat<C64>) -> (Vec<f64>, Mat<C64>) {
    match h.self_adjoint_eigen(Side::Lower) {
        Ok(evd) => {
            let s = evd.S();
            let values = (0..h.nrows()).map(|i| s[i].re).collect();
            (values, evd.U().to_owned())
        }
        // A Hermitian eigenproblem of finite entries does not fail; keep the zero matrix if it does.
        Err(_) => (vec![0.0; h.nrows()], Mat::zeros(h.nrows(), h.nrows())),
    }
}

/// Euclidean (Frobenius) projection on the PSD cone: negative eigenvalues clamped to zero.
fn project_psd(h: &Mat<C64>) -> Mat<C64> {
    let (values, u) = eigen(h);
    let n = h.nrows();
    Mat::from_fn(n, n, |i, j| {
        (0..n)
            .filter(|&k| values[k] > 0.0)
            .map(|k| u[(i, k)] * u[(j, k)].conj() * values[k])
            .sum()
    })
}

/// `a = sqrt(lambda_max) conj(v_max)`, since `X v = conj(a) (a^T v)` for `X = conj(a) a^T`.
pub(crate) fn leading_row(h: &Mat<C64>) -> Vec<C64> {
    let (values, u) = eigen(h);
    let top = values.len() - 1;
    let scale = values[top].max(0.0).sqrt();
    (0..h.nrows()).map(|i| u[(i, top)].conj() * scale).collect()
}
