//! A lantern's input basis (Lin et al. 2022): N complex fields on the focal grid over the lantern
//! entrance, whose overlaps with an incident field give the basis coordinates that the
//! propagation matrix maps to the port amplitudes.

use faer::{Mat, Side};
use num_complex::Complex64 as C64;

use crate::error::{ModelError, Result};
use crate::grid::Grid;

/// `N` fields on a focal grid (micrometres), `fields[k * grid.len() + p]`.
#[derive(Debug, Clone)]
pub struct InputBasis {
    pub grid: Grid,
    pub fields: Vec<C64>,
    /// One label a field (an LP mode, a port number).
    pub labels: Vec<String>,
}

impl InputBasis {
    /// Checks that `fields` holds `labels.len()` fields on `grid`, all finite.
    pub fn new(grid: Grid, fields: Vec<C64>, labels: Vec<String>) -> Result<Self> {
        if labels.is_empty() || fields.len() != labels.len() * grid.len() {
            return Err(ModelError::Shape {
                origin: "input basis".into(),
                array: "fields".into(),
                found: vec![fields.len()],
                expected: format!("{} fields x {} pixels", labels.len(), grid.len()),
            });
        }
        if let Some(index) = fields.iter().position(|z| !(z.re.is_finite() && z.im.is_finite())) {
            return Err(ModelError::NonFinite {
                origin: "input basis".into(),
                array: "fields".into(),
                index,
            });
        }
        Ok(Self { grid, fields, labels })
    }

    /// Number of fields.
    pub fn len(&self) -> usize {
        self.labels.len()
    }

    /// True for an empty basis (never, once constructed).
    pub fn is_empty(&self) -> bool {
        self.labels.is_empty()
    }

    /// Field `k`.
    pub fn field(&self, k: usize) -> &[C64] {
        let p = self.grid.len();
        &self.fields[k * p..(k + 1) * p]
    }

    /// Basis coordinates `<b_k, E> = sum conj(b_k) E w` of a focal field.
    pub fn project(&self, focal_field: &[C64]) -> Vec<C64> {
        let w = self.grid.weight();
        (0..self.len())
            .map(|k| {
                self.field(k)
                    .iter()
                    .zip(focal_field)
                    .map(|(b, e)| b.conj() * e)
                    .sum::<C64>()
                    * w
            })
            .collect()
    }

    /// `sum_k c_k b_k`, the adjoint of [`Self::project`].
    pub fn synthesize(&self, coordinates: &[C64]) -> Vec<C64> {
        let mut out = vec![C64::default(); self.grid.len()];
        for (k, c) in coordinates.iter().enumerate() {
            for (o, b) in out.iter_mut().zip(self.field(k)) {
                *o += c * b;
            }
        }
        out
    }

    /// Gram matrix `G_kl = <b_k, b_l>`, row-major.
    pub fn gram(&self) -> Vec<C64> {
        let n = self.len();
        let mut g = vec![C64::default(); n * n];
        for k in 0..n {
            let proj = self.project(self.field(k));
            for l in 0..n {
                g[l * n + k] = proj[l];
            }
        }
        g
    }

    /// Eigenvalues (ascending) and eigenvectors of the Gram matrix.
    fn gram_eigen(&self) -> Result<(Vec<f64>, Mat<C64>)> {
        let n = self.len();
        let g = self.gram();
        let gram = Mat::<C64>::from_fn(n, n, |i, j| g[i * n + j]);
        let eig = gram
            .self_adjoint_eigen(Side::Lower)
            .map_err(|e| ModelError::Physics(format!("eigen-decomposition of the basis Gram matrix failed: {e:?}")))?;
        Ok(((0..n).map(|i| eig.S()[i].re).collect(), eig.U().to_owned()))
    }

    /// Eigenvalues of the Gram matrix, ascending: the powers the basis holds along its principal
    /// directions (all 1 for an orthonormal basis).
    pub fn gram_eigenvalues(&self) -> Result<Vec<f64>> {
        Ok(self.gram_eigen()?.0)
    }

    /// Symmetric (Lowdin) orthonormalisation `B' = G^{-1/2} B`: the orthonormal basis closest to
    /// the given fields. Refused if the fields are nearly dependent on this grid.
    pub fn orthonormalised(&self) -> Result<Self> {
        let n = self.len();
        let (values, u) = self.gram_eigen()?;
        let largest = values.iter().copied().fold(0.0, f64::max);
        let smallest = values.iter().copied().fold(f64::INFINITY, f64::min);
        if smallest.is_nan() || smallest <= 1e-10 * largest {
            return Err(ModelError::Physics(format!(
                "the {n} basis fields are linearly dependent on this focal window (Gram eigenvalues {smallest:.3e} .. {largest:.3e})"
            )));
        }
        // b'_k = sum_l X_kl b_l with X = (G^{-1/2})^T, so that conj(X) G X^T = I.
        let mut fields = vec![C64::default(); self.fields.len()];
        for k in 0..n {
            for l in 0..n {
                let c: C64 = (0..n)
                    .map(|i| u[(l, i)] * values[i].powf(-0.5) * u[(k, i)].conj())
                    .sum();
                let out = &mut fields[k * self.grid.len()..(k + 1) * self.grid.len()];
                for (o, b) in out.iter_mut().zip(self.field(l)) {
                    *o += c * b;
                }
            }
        }
        Self::new(self.grid.clone(), fields, self.labels.clone())
    }
}
