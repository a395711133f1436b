//! Anderson acceleration of a fixed-point iteration `x <- G(x)` in `R^d` (type II, Walker & Ni
//! 2011), with a memory of the last `m` steps: with residuals `f_k = G(x_k) - x_k`,
//!
//! `x_{k+1} = G(x_k) - sum_j gamma_j dG_j`, `gamma = argmin || f_k - sum_j gamma_j dF_j ||`,
//!
//! `dF_j`, `dG_j` the differences of consecutive residuals and images. The least squares is solved
//! by modified Gram-Schmidt, skipping a difference that is nearly dependent on the earlier ones.
//! All storage is allocated once.

/// A difference whose part orthogonal to the newer ones is below this fraction of its norm is
/// skipped.
const DEPENDENT: f64 = 1e-10;

/// The history and scratch of one accelerated iteration.
#[derive(Debug, Clone)]
pub(crate) struct Anderson {
    dim: usize,
    memory: usize,
    /// Differences stored (at most `memory`), the newest in slot `newest`.
    len: usize,
    newest: usize,
    /// `[memory x dim]` ring buffers of `dF` and `dG`.
    df: Vec<f64>,
    dg: Vec<f64>,
    /// The previous residual and image, when `has_previous`.
    f_prev: Vec<f64>,
    g_prev: Vec<f64>,
    has_previous: bool,
    /// The current residual.
    f: Vec<f64>,
    /// Gram-Schmidt scratch: orthonormal columns `[memory x dim]`, `R` `[memory x memory]`, the
    /// slots of the kept differences and their coefficients.
    q: Vec<f64>,
    r: Vec<f64>,
    kept: Vec<usize>,
    gamma: Vec<f64>,
}

impl Anderson {
    /// An empty history for vectors of length `dim`, remembering `memory >= 1` differences.
    pub(crate) fn new(dim: usize, memory: usize) -> Self {
        assert!(memory >= 1, "Anderson acceleration needs a memory of at least one step");
        Self {
            dim,
            memory,
            len: 0,
            newest: 0,
            df: vec![0.0; memory * dim],
            dg: vec![0.0; memory * dim],
            f_prev: vec![0.0; dim],
            g_prev: vec![0.0; dim],
            has_previous: false,
            f: vec![0.0; dim],
            q: vec![0.0; memory * dim],
            r: vec![0.0; memory * memory],
            kept: Vec::with_capacity(memory),
            gamma: vec![0.0; memory],
        }
    }

    /// Forgets the history: the next step is the plain `G(x)`.
    pub(crate) fn reset(&mut self) {
        self.len = 0;
        self.has_previous = false;
    }

    /// The next iterate from `x` and its image `g = G(x)`, into `next`; false when it is the plain
    /// `g` (no usable history yet).
    pub(crate) fn step(&mut self, x: &[f64], g: &[f64], next: &mut [f64]) -> bool {
        let d = self.dim;
        for ((f, g), x) in self.f.iter_mut().zip(g).zip(x) {
            *f = g - x;
        }
        if self.has_previous {
            let slot = (self.newest + 1) % self.memory;
            let range = slot * d..(slot + 1) * d;
            for (i, (df, dg)) in self.df[range.clone()].iter_mut().zip(&mut self.dg[range]).enumerate() {
                *df = self.f[i] - self.f_prev[i];
                *dg = g[i] - self.g_prev[i];
            }
            self.newest = slot;
            self.len = (self.len + 1).min(self.memory);
        }
        self.f_prev.copy_from_slice(&self.f);
        self.g_prev.copy_from_slice(g);
        self.has_previous = true;
        self.solve();
        next.copy_from_slice(g);
        for (&slot, &gamma) in self.kept.iter().zip(&self.gamma) {
            for (n, dg) in next.iter_mut().zip(&self.dg[slot * d..(slot + 1) * d]) {
                *n -= gamma * dg;
            }
        }
        !self.kept.is_empty()
    }

    /// `gamma = argmin || f - dF gamma ||` over the kept differences, newest first.
    fn solve(&mut self) {
        let (d, m) = (self.dim, self.memory);
        self.kept.clear();
        for age in 0..self.len {
            let slot = (self.newest + m - age) % m;
            let column = self.kept.len();
            let (done, rest) = self.q.split_at_mut(column * d);
            let q = &mut rest[..d];
            q.copy_from_slice(&self.df[slot * d..(slot + 1) * d]);
            let norm = q.iter().map(|v| v * v).sum::<f64>().sqrt();
            for (i, qi) in done.chunks_exact(d).enumerate() {
                let dot: f64 = qi.iter().zip(q.iter()).map(|(a, b)| a * b).sum();
                for (v, a) in q.iter_mut().zip(qi) {
                    *v -= dot * a;
                }
                self.r[i * m + column] = dot;
            }
            let remaining = q.iter().map(|v| v * v).sum::<f64>().sqrt();
            // Also skips a zero or non-finite difference.
            if remaining.is_nan() || remaining <= DEPENDENT * norm {
                continue;
            }
            for v in q.iter_mut() {
                *v /= remaining;
            }
            self.r[column * m + column] = remaining;
            self.kept.push(slot);
        }
        // gamma = R^-1 Q^T f by back substitution.
        let k = self.kept.len();
        for i in (0..k).rev() {
            let qtf: f64 = self.q[i * d..(i + 1) * d].iter().zip(&self.f).map(|(a, b)| a * b).sum();
            let known: f64 = (i + 1..k).map(|l| self.r[i * m + l] * self.gamma[l]).sum();
            self.gamma[i] = (qtf - known) / self.r[i * m + i];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// On an affine map `G(x) = A x + b` in `d` dimensions, a memory of `d` steps solves the fixed
    /// point `(I - A) x = b` in about `d + 1` steps, where the plain iteration crawls.
    #[test]
    fn solves_an_affine_fixed_point_in_dim_plus_one_steps() {
        let d = 5;
        let a: Vec<f64> = (0..d * d)
            .map(|i| {
                if i % (d + 1) == 0 {
                    0.95
                } else {
                    0.02 * ((i as f64) * 1.3).sin()
                }
            })
            .collect();
        let b: Vec<f64> = (0..d).map(|i| (i as f64 + 1.0).cos()).collect();
        let map = |x: &[f64]| -> Vec<f64> {
            (0..d)
                .map(|i| (0..d).map(|j| a[i * d + j] * x[j]).sum::<f64>() + b[i])
                .collect()
        };
        let mut anderson = Anderson::new(d, d);
        let mut x = vec![0.0; d];
        let mut next = vec![0.0; d];
        let mut steps = 0;
        while steps < 50 {
            let g = map(&x);
            let residual = g.iter().zip(&x).map(|(g, x)| (g - x).powi(2)).sum::<f64>().sqrt();
            if residual < 1e-11 {
                break;
            }
            anderson.step(&x, &g, &mut next);
            x.copy_from_slice(&next);
            steps += 1;
        }
        assert!(steps <= d + 2, "{steps} steps");
    }
}
