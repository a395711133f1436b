//! The lantern's propagation matrix `A` (`N x N`, rows are ports): port amplitudes `A f` of
//! fitting-basis coordinates `f`, intensities `y_p = |(A f)_p|^2`, and their exact derivative
//! with respect to `A` (what characterization fits).

use num_complex::Complex64 as C64;

/// Port amplitudes `A f` for a row-major `N x N` matrix.
pub fn port_amplitudes(a: &[C64], f: &[C64]) -> Vec<C64> {
    let n = f.len();
    (0..n)
        .map(|p| a[p * n..(p + 1) * n].iter().zip(f).map(|(x, y)| x * y).sum())
        .collect()
}

/// The `n x n` identity, row-major: the propagation matrix of a basis that is its own ports.
pub fn identity(n: usize) -> Vec<C64> {
    let mut a = vec![C64::default(); n * n];
    for i in 0..n {
        a[i * n + i] = C64::new(1.0, 0.0);
    }
    a
}

/// Port intensities `|A f|^2`.
pub fn intensities(a: &[C64], f: &[C64]) -> Vec<f64> {
    port_amplitudes(a, f).iter().map(|v| v.norm_sqr()).collect()
}

/// Intensities and their derivative with respect to `A`: `y_p` depends on row `p` only, and
/// `G[p * N + k] = dy_p / dRe(A_pk) + i dy_p / dIm(A_pk) = 2 (A f)_p conj(f_k)`.
pub fn intensities_and_gradient(a: &[C64], f: &[C64]) -> (Vec<f64>, Vec<C64>) {
    let n = f.len();
    let v = port_amplitudes(a, f);
    let mut g = vec![C64::default(); n * n];
    for p in 0..n {
        for k in 0..n {
            g[p * n + k] = 2.0 * v[p] * f[k].conj();
        }
    }
    (v.iter().map(|z| z.norm_sqr()).collect(), g)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gradient_matches_central_differences() {
        let n = 5;
        let a: Vec<C64> = (0..n * n)
            .map(|i| C64::new((i as f64 * 0.7).sin(), (i as f64 * 1.3).cos()))
            .collect();
        let f: Vec<C64> = (0..n)
            .map(|i| C64::new(0.3 * i as f64 - 0.5, (i as f64).sin()))
            .collect();
        let (_, g) = intensities_and_gradient(&a, &f);
        let h = 1e-6;
        for idx in 0..n * n {
            let (p, _) = (idx / n, idx % n);
            for (dir, part) in [(C64::new(h, 0.0), g[idx].re), (C64::new(0.0, h), g[idx].im)] {
                let mut plus = a.clone();
                plus[idx] += dir;
                let mut minus = a.clone();
                minus[idx] -= dir;
                let fd = (intensities(&plus, &f)[p] - intensities(&minus, &f)[p]) / (2.0 * h);
                assert!(
                    (fd - part).abs() <= 1e-6 * part.abs().max(1e-3),
                    "{idx}: {fd} vs {part}"
                );
            }
        }
    }
}
