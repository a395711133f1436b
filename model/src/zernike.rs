//! Zernike polynomials in Noll's ordering, unit RMS over the continuous disk (Noll 1976), with
//! exactly hcipy's convention (`make_zernike_basis`):
//! `Z_j = sqrt(n+1) R_n^|m|(2r/D) * {1; sqrt2 cos(m t); sqrt2 sin(|m| t)}`, even `j` cosine,
//! odd `j` sine, zero outside the disk.

use crate::error::{ModelError, Result};
use crate::grid::Grid;

/// Radial order `n` and signed azimuthal order `m` of Noll index `j >= 1` (negative `m`: sine).
pub fn noll_to_nm(j: usize) -> (usize, i64) {
    assert!(j >= 1, "Noll indices start at 1");
    let mut n = 0usize;
    let mut j1 = j - 1;
    while j1 > n {
        n += 1;
        j1 -= n;
    }
    let magnitude = (n % 2) + 2 * ((j1 + (n + 1) % 2) / 2);
    let m = magnitude as i64;
    (n, if j % 2 == 0 { m } else { -m })
}

/// Name of the low-order Noll modes (the paper's 9 sensed modes are Noll 2..=10).
pub fn noll_name(j: usize) -> String {
    match j {
        1 => "piston".into(),
        2 => "tip".into(),
        3 => "tilt".into(),
        4 => "focus".into(),
        5 => "astigmatism-oblique".into(),
        6 => "astigmatism-vertical".into(),
        7 => "coma-vertical".into(),
        8 => "coma-horizontal".into(),
        9 => "trefoil-vertical".into(),
        10 => "trefoil-oblique".into(),
        11 => "spherical".into(),
        _ => {
            let (n, m) = noll_to_nm(j);
            format!("Z{j}(n={n},m={m})")
        }
    }
}

/// Zernike radial polynomial `R_n^m(rho)` for `m <= n`, `n - m` even, through the stable
/// three-term recurrence of the Jacobi polynomial `R_n^m(rho) = rho^m P_k^(0,m)(2 rho^2 - 1)`,
/// `k = (n - m) / 2` (Abramowitz & Stegun 22.7.1).
pub fn radial(n: usize, m: usize, rho: f64) -> f64 {
    debug_assert!(m <= n && (n - m) % 2 == 0);
    let k = (n - m) / 2;
    let x = 2.0 * rho * rho - 1.0;
    let beta = m as f64;
    let mut p_prev = 1.0;
    let mut p = if k == 0 {
        1.0
    } else {
        1.0 + (beta + 2.0) * (x - 1.0) / 2.0
    };
    for kk in 2..=k {
        let kf = kk as f64;
        let s = 2.0 * kf + beta;
        let a1 = 2.0 * kf * (kf + beta) * (s - 2.0);
        let a2 = (s - 1.0) * (s * (s - 2.0) * x - beta * beta);
        let a3 = 2.0 * (kf - 1.0) * (kf + beta - 1.0) * s;
        let next = (a2 * p - a3 * p_prev) / a1;
        p_prev = p;
        p = next;
    }
    p * rho.powi(m as i32)
}

/// Value of Noll mode `j` at `(x, y)` for a disk of diameter `diameter` centred on the origin.
pub fn zernike(j: usize, diameter: f64, x: f64, y: f64) -> f64 {
    let (n, m) = noll_to_nm(j);
    let rho = 2.0 * (x * x + y * y).sqrt() / diameter;
    if rho > 1.0 {
        return 0.0;
    }
    let r = (n as f64 + 1.0).sqrt() * radial(n, m.unsigned_abs() as usize, rho);
    let theta = y.atan2(x);
    let ma = m.unsigned_abs() as f64;
    match m.signum() {
        0 => r,
        1 => r * std::f64::consts::SQRT_2 * (ma * theta).cos(),
        _ => r * std::f64::consts::SQRT_2 * (ma * theta).sin(),
    }
}

/// A set of Zernike modes sampled on a grid: `values[i * grid.len() + p]` is mode `nolls[i]`
/// at pixel `p`.
#[derive(Debug, Clone)]
pub struct ZernikeBasis {
    pub nolls: Vec<usize>,
    pub values: Vec<f64>,
}

impl ZernikeBasis {
    /// Samples the Noll modes `nolls` on `grid` for a pupil of diameter `diameter`.
    pub fn new(grid: &Grid, diameter: f64, nolls: &[usize]) -> Result<Self> {
        if let Some(&bad) = nolls.iter().find(|&&j| j == 0) {
            return Err(ModelError::Parameter {
                name: "noll index",
                value: bad as f64,
                expected: "Noll indices start at 1 (piston)".into(),
            });
        }
        let mut values = Vec::with_capacity(nolls.len() * grid.len());
        for &j in nolls {
            values.extend(grid.evaluate(|x, y| zernike(j, diameter, x, y)));
        }
        Ok(Self {
            nolls: nolls.to_vec(),
            values,
        })
    }

    /// The Noll modes `first..first + count` (the paper's 9 sensed modes: `first = 2, count = 9`).
    pub fn noll_range(grid: &Grid, diameter: f64, first: usize, count: usize) -> Result<Self> {
        let nolls: Vec<usize> = (first..first + count).collect();
        Self::new(grid, diameter, &nolls)
    }

    /// Number of modes.
    pub fn len(&self) -> usize {
        self.nolls.len()
    }

    /// True when the basis holds no mode.
    pub fn is_empty(&self) -> bool {
        self.nolls.is_empty()
    }

    /// Samples of mode `i`.
    pub fn mode(&self, i: usize) -> &[f64] {
        let p = self.values.len() / self.nolls.len();
        &self.values[i * p..(i + 1) * p]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn noll_indices_map_to_textbook_orders() {
        let expected = [
            (1, (0, 0)),
            (2, (1, 1)),
            (3, (1, -1)),
            (4, (2, 0)),
            (5, (2, -2)),
            (6, (2, 2)),
            (7, (3, -1)),
            (8, (3, 1)),
            (9, (3, -3)),
            (10, (3, 3)),
            (11, (4, 0)),
            (12, (4, 2)),
            (13, (4, -2)),
            (22, (6, 0)),
        ];
        for (j, nm) in expected {
            assert_eq!(noll_to_nm(j), nm, "j = {j}");
        }
    }

    #[test]
    fn radial_polynomials_match_explicit_forms() {
        for &rho in &[0.0, 0.3, 0.71, 1.0] {
            let r2: f64 = rho * rho;
            assert!((radial(4, 0, rho) - (6.0 * r2 * r2 - 6.0 * r2 + 1.0)).abs() < 1e-14);
            assert!((radial(5, 1, rho) - (10.0 * r2 * r2 * rho - 12.0 * r2 * rho + 3.0 * rho)).abs() < 1e-14);
            assert!((radial(6, 6, rho) - r2 * r2 * r2).abs() < 1e-14);
            assert!((radial(0, 0, rho) - 1.0).abs() < 1e-15);
        }
        // R_n^m(1) = 1 for every admissible pair, even at high order.
        for n in 0..40 {
            for m in (n % 2..=n).step_by(2) {
                assert!((radial(n, m, 1.0) - 1.0).abs() < 1e-10, "n={n} m={m}");
            }
        }
    }

    #[test]
    fn modes_are_unit_rms_and_orthogonal_on_a_fine_disk() {
        let g = Grid::cell_centred(400, 2.0);
        let b = ZernikeBasis::noll_range(&g, 2.0, 1, 15).unwrap();
        let inside: Vec<bool> = g.evaluate(|x, y| x * x + y * y <= 1.0);
        let count = inside.iter().filter(|&&v| v).count() as f64;
        for i in 0..b.len() {
            for k in 0..=i {
                let dot: f64 = (0..g.len())
                    .filter(|&p| inside[p])
                    .map(|p| b.mode(i)[p] * b.mode(k)[p])
                    .sum::<f64>()
                    / count;
                let want = if i == k { 1.0 } else { 0.0 };
                assert!((dot - want).abs() < 1e-2, "<Z{}, Z{}> = {dot}", i + 1, k + 1);
            }
        }
    }
}
