//! Thin row-major wrappers over faer's matrix product, so hot paths pass borrowed slices
//! instead of copying into matrix types.

use faer::linalg::matmul::matmul;
use faer::{Accum, MatMut, MatRef, Par};
use num_complex::Complex64 as C64;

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
