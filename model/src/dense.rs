//! Thin row-major wrappers over faer's matrix product, so hot paths pass borrowed slices
//! instead of copying into matrix types.

use faer::linalg::matmul::matmul;
use faer::{Accum, Mat, MatMut, MatRef, Par};
use num_complex::Complex64 as C64;

use crate::error::{ModelError, Result};

/// Whether the left operand of a product is conjugated (`conj(A) B` instead of `A B`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Conj {
    No,
    Yes,
}

/// `dst[m x n] = alpha * op(a)[m x k] * b[k x n]`, all row-major, `op` the optional conjugate.
pub fn matmul_c64(dst: &mut [C64], a: &[C64], conj_a: Conj, b: &[C64], (m, k, n): (usize, usize, usize), alpha: C64) {
    let dst = MatMut::from_row_major_slice_mut(dst, m, n);
    let a = MatRef::from_row_major_slice(a, m, k);
    let b = MatRef::from_row_major_slice(b, k, n);
    match conj_a {
        Conj::No => matmul(dst, Accum::Replace, a, b, alpha, Par::Seq),
        Conj::Yes => matmul(dst, Accum::Replace, a.conjugate(), b, alpha, Par::Seq),
    }
}

/// `dst[m x n] = a[m x k] * b[k x n]` in single precision, all row-major, on `par` threads.
pub fn matmul_f32(dst: &mut [f32], a: &[f32], b: &[f32], (m, k, n): (usize, usize, usize), par: Par) {
    let dst = MatMut::from_row_major_slice_mut(dst, m, n);
    let a = MatRef::from_row_major_slice(a, m, k);
    let b = MatRef::from_row_major_slice(b, k, n);
    matmul(dst, Accum::Replace, a, b, 1.0f32, par);
}

/// How a matrix is inverted from its SVD `A = U S V^T`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Regularisation {
    /// Drop singular values below `fraction` of the largest.
    Cutoff { fraction: f64 },
    /// `S^+ = s / (s^2 + lambda^2)`.
    Tikhonov { lambda: f64 },
    /// Tikhonov with `lambda = rcond * s_max`, as hcipy's `inverse_tikhonov`.
    RelativeTikhonov { rcond: f64 },
}

/// A regularised pseudo-inverse and the spectrum it came from.
#[derive(Debug, Clone)]
pub struct PseudoInverse {
    /// `V S^+ U^T`, row-major `[cols x rows]`.
    pub matrix: Vec<f64>,
    /// Singular values of `A`, descending.
    pub singular_values: Vec<f64>,
}

impl Regularisation {
    /// Checks the parameter: a cutoff in `[0, 1)` (below 0 every zero singular value is inverted,
    /// from 1 none is kept), a Tikhonov term finite and `>= 0`.
    fn validated(self) -> Result<Self> {
        let (name, value, ok, expected) = match self {
            Self::Cutoff { fraction } => (
                "singular-value cutoff",
                fraction,
                (0.0..1.0).contains(&fraction),
                "a fraction of the largest singular value in [0, 1)",
            ),
            Self::Tikhonov { lambda } => (
                "Tikhonov lambda",
                lambda,
                lambda >= 0.0 && lambda.is_finite(),
                "finite and >= 0",
            ),
            Self::RelativeTikhonov { rcond } => (
                "Tikhonov rcond",
                rcond,
                rcond >= 0.0 && rcond.is_finite(),
                "finite and >= 0",
            ),
        };
        if ok {
            Ok(self)
        } else {
            Err(ModelError::Parameter {
                name,
                value,
                expected: expected.into(),
            })
        }
    }
}

/// The regularised pseudo-inverse of a real row-major `rows x cols` matrix.
pub fn regularised_pseudo_inverse(
    a: &[f64],
    rows: usize,
    cols: usize,
    regularisation: Regularisation,
) -> Result<PseudoInverse> {
    let regularisation = regularisation.validated()?;
    let svd = MatRef::from_row_major_slice(a, rows, cols)
        .thin_svd()
        .map_err(|e| ModelError::Physics(format!("SVD of a {rows} x {cols} matrix failed: {e:?}")))?;
    let (u, v) = (svd.U(), svd.V());
    let s: Vec<f64> = (0..rows.min(cols)).map(|i| svd.S()[i]).collect();
    let largest = s.iter().copied().fold(0.0, f64::max);
    let tikhonov = |x: f64, lambda: f64| if x > 0.0 { x / (x * x + lambda * lambda) } else { 0.0 };
    let inverse: Vec<f64> = s
        .iter()
        .map(|&x| match regularisation {
            Regularisation::Cutoff { fraction } => {
                if x > fraction * largest {
                    1.0 / x
                } else {
                    0.0
                }
            }
            Regularisation::Tikhonov { lambda } => tikhonov(x, lambda),
            Regularisation::RelativeTikhonov { rcond } => tikhonov(x, rcond * largest),
        })
        .collect();
    let scaled_v = Mat::<f64>::from_fn(cols, s.len(), |i, r| v[(i, r)] * inverse[r]);
    let mut matrix = vec![0.0; cols * rows];
    matmul(
        MatMut::from_row_major_slice_mut(&mut matrix, cols, rows),
        Accum::Replace,
        scaled_v.as_ref(),
        u.transpose(),
        1.0,
        Par::rayon(0),
    );
    let mut singular_values = s;
    singular_values.sort_by(|a, b| b.total_cmp(a));
    Ok(PseudoInverse {
        matrix,
        singular_values,
    })
}

/// Singular values, descending, of a real row-major `m x n` matrix.
pub fn singular_values(a: &[f64], m: usize, n: usize) -> Vec<f64> {
    let a = MatRef::from_row_major_slice(a, m, n);
    let mut s = a.singular_values().unwrap_or_default();
    s.sort_by(|x, y| y.total_cmp(x));
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn products_match_naive_loops() {
        let (m, k, n) = (3, 4, 2);
        let a: Vec<C64> = (0..m * k).map(|i| C64::new(i as f64, 1.0 - i as f64)).collect();
        let b: Vec<C64> = (0..k * n).map(|i| C64::new(0.5 * i as f64, 2.0)).collect();
        let mut d = vec![C64::default(); m * n];
        matmul_c64(&mut d, &a, Conj::Yes, &b, (m, k, n), C64::new(0.0, 2.0));
        for i in 0..m {
            for j in 0..n {
                let want: C64 = (0..k).map(|l| a[i * k + l].conj() * b[l * n + j]).sum::<C64>() * C64::new(0.0, 2.0);
                assert!((d[i * n + j] - want).norm() < 1e-12);
            }
        }
    }

    #[test]
    fn pseudo_inverse_inverts_a_full_rank_matrix_and_damps_a_weak_direction() {
        let (rows, cols) = (5, 3);
        let a: Vec<f64> = (0..rows * cols).map(|i| ((i * 7 % 11) as f64 - 5.0) / 3.0).collect();
        let exact = regularised_pseudo_inverse(&a, rows, cols, Regularisation::Cutoff { fraction: 0.0 }).unwrap();
        // pinv(A) A = I for a full column rank A.
        for i in 0..cols {
            for j in 0..cols {
                let v: f64 = (0..rows).map(|k| exact.matrix[i * rows + k] * a[k * cols + j]).sum();
                assert!((v - if i == j { 1.0 } else { 0.0 }).abs() < 1e-12, "{i} {j}: {v}");
            }
        }
        // Tikhonov shrinks A^+ A to s^2 / (s^2 + lambda^2) along each singular direction: its trace.
        let lambda = 0.7;
        let damped = regularised_pseudo_inverse(&a, rows, cols, Regularisation::Tikhonov { lambda }).unwrap();
        let trace: f64 = (0..cols)
            .map(|i| {
                (0..rows)
                    .map(|k| damped.matrix[i * rows + k] * a[k * cols + i])
                    .sum::<f64>()
            })
            .sum();
        let want: f64 = exact
            .singular_values
            .iter()
            .map(|s| s * s / (s * s + lambda * lambda))
            .sum();
        assert!((trace - want).abs() < 1e-12, "{trace} vs {want}");
    }

    #[test]
    fn a_meaningless_regularisation_is_refused_and_a_zero_singular_value_is_not_inverted() {
        let a = [1.0, 0.0, 0.0, 0.0];
        for fraction in [-1e-3, 1.0, f64::NAN] {
            let err = regularised_pseudo_inverse(&a, 2, 2, Regularisation::Cutoff { fraction }).unwrap_err();
            assert!(err.to_string().contains("singular-value cutoff"), "{err}");
        }
        for regularisation in [
            Regularisation::Tikhonov { lambda: -1.0 },
            Regularisation::RelativeTikhonov { rcond: f64::INFINITY },
        ] {
            assert!(regularised_pseudo_inverse(&a, 2, 2, regularisation).is_err());
        }
        let plain = regularised_pseudo_inverse(&a, 2, 2, Regularisation::Tikhonov { lambda: 0.0 }).unwrap();
        assert_eq!(plain.matrix, vec![1.0, 0.0, 0.0, 0.0]);
    }

    #[test]
    fn single_precision_product_matches_naive_loop() {
        let (m, k, n) = (2, 5, 3);
        let a: Vec<f32> = (0..m * k).map(|i| i as f32 - 3.0).collect();
        let b: Vec<f32> = (0..k * n).map(|i| 0.25 * i as f32).collect();
        let mut d = vec![0.0f32; m * n];
        matmul_f32(&mut d, &a, &b, (m, k, n), Par::Seq);
        for i in 0..m {
            for j in 0..n {
                let want: f32 = (0..k).map(|l| a[i * k + l] * b[l * n + j]).sum();
                assert_eq!(d[i * n + j], want);
            }
        }
    }
}
