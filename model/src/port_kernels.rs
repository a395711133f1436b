//! The hot loops of the forward model: port amplitudes `v = T u` and the Jacobian's contraction
//! `J_nm = -2 sum_k Z_mk X_nk`, `X_nk = Im(conj(v_n) T_nk u_k)`, over the active pupil pixels.
//!
//! The operator is stored pixel-major ([`PortLayout`]): per pixel, the real and the imaginary
//! parts of eight ports at a time in two [`Lane`]s, and the last `r <= 4` ports packed in one
//! lane as `[Re | Im]`. One pass streams it once with each pixel's phasor broadcast:
//! `P = sum_k cos_k T_k`, `Q = sum_k sin_k T_k` give `Re v = P_re - Q_im`, `Im v = Q_re + P_im`.
//! The pixel count is padded to a multiple of eight with zeros.

// Lane loops index several arrays in step: the form the vectoriser reads best.
#![allow(clippy::needless_range_loop)]

use num_complex::Complex64 as C64;

use crate::simd::{LANES, Lane, multiversion};

/// A linear map from the active pupil pixels to `rows` complex outputs (see the module notes).
#[derive(Debug, Clone)]
pub struct PortLayout {
    pub rows: usize,
    /// Active pixels, padded to a multiple of [`LANES`].
    pub pixels: usize,
    /// Full chunks of eight rows (two lanes each, real then imaginary).
    full: usize,
    /// Rows in the packed tail lane (0 when none).
    tail: usize,
    lanes: Vec<Lane>,
}

/// Where row `n`'s real and imaginary parts sit: `(lane, slot)` pairs within a pixel.
fn slots(full: usize, n: usize) -> ((usize, usize), (usize, usize)) {
    if n < full * LANES {
        let (chunk, slot) = (n / LANES, n % LANES);
        ((2 * chunk, slot), (2 * chunk + 1, slot))
    } else {
        let i = n - full * LANES;
        ((2 * full, i), (2 * full, i + LANES / 2))
    }
}

impl PortLayout {
    /// Lays out `op[n * stride + active[k]] * weight[active[k]]`.
    pub fn new(op: &[C64], rows: usize, stride: usize, active: &[usize], weight: &[f64]) -> Self {
        let pixels = active.len().div_ceil(LANES) * LANES;
        let rest = rows % LANES;
        // A tail of more than four rows takes a full (padded) chunk instead.
        let (full, tail) = if rest > LANES / 2 {
            (rows.div_ceil(LANES), 0)
        } else {
            (rows / LANES, rest)
        };
        let per_pixel = 2 * full + usize::from(tail > 0);
        let mut lanes = vec![Lane::default(); pixels * per_pixel];
        for n in 0..rows {
            let ((lr, sr), (li, si)) = slots(full, n);
            for (k, &p) in active.iter().enumerate() {
                let z = op[n * stride + p] * weight[p];
                lanes[k * per_pixel + lr].0[sr] = z.re;
                lanes[k * per_pixel + li].0[si] = z.im;
            }
        }
        Self {
            rows,
            pixels,
            full,
            tail,
            lanes,
        }
    }

    fn per_pixel(&self) -> usize {
        2 * self.full + usize::from(self.tail > 0)
    }

    /// `out[n] = sum_k op_nk (cos_k + i sin_k)`.
    pub fn apply(&self, cos: &[f64], sin: &[f64], out: &mut [C64]) {
        assert!(cos.len() == self.pixels && sin.len() == self.pixels && out.len() == self.rows);
        let per_pixel = self.per_pixel();
        let mut sums = vec![Lane::default(); 2 * per_pixel];
        for first in (0..per_pixel).step_by(APPLY_TILE) {
            let lanes = (first, per_pixel.min(first + APPLY_TILE));
            apply_dispatch(&self.lanes, per_pixel, lanes, cos, sin, &mut sums);
        }
        let (p, q) = sums.split_at(per_pixel);
        for (n, o) in out.iter_mut().enumerate() {
            let ((lr, sr), (li, si)) = slots(self.full, n);
            *o = C64::new(p[lr].0[sr] - q[li].0[si], q[lr].0[sr] + p[li].0[si]);
        }
    }

    /// `jacobian[n * M + m] = -2 sum_k Im(conj(v_n) op_nk u_k) modes[m * pixels + k]` with
    /// `u_k = cos_k + i sin_k`, for mode-major `modes` `[M x pixels]`.
    pub fn jacobian(&self, modes: &[f64], cos: &[f64], sin: &[f64], v: &[C64], jacobian: &mut [f64]) {
        let m = modes.len() / self.pixels;
        assert!(v.len() == self.rows && jacobian.len() == self.rows * m);
        // X = s (Tr vr + Ti vi) + c (Ti vr - Tr vi): per lane, coefficients of s and c.
        let per_pixel = self.per_pixel();
        let mut on_sin = vec![Lane::default(); per_pixel];
        let mut on_cos = vec![Lane::default(); per_pixel];
        for (n, z) in v.iter().enumerate() {
            let ((lr, sr), (li, si)) = slots(self.full, n);
            on_sin[lr].0[sr] = z.re;
            on_sin[li].0[si] = z.im;
            on_cos[lr].0[sr] = -z.im;
            on_cos[li].0[si] = z.re;
        }
        let groups = self.full + usize::from(self.tail > 0);
        let mut acc = vec![Lane::default(); groups * m];
        for first in (0..groups).step_by(JACOBIAN_TILE) {
            let shape = (
                self.full,
                per_pixel,
                self.pixels,
                first,
                groups.min(first + JACOBIAN_TILE),
            );
            jacobian_dispatch(&self.lanes, shape, modes, cos, sin, &on_sin, &on_cos, &mut acc);
        }
        for n in 0..self.rows {
            for k in 0..m {
                let value = if n < self.full * LANES {
                    acc[(n / LANES) * m + k].0[n % LANES]
                } else {
                    let (i, lane) = (n - self.full * LANES, &acc[self.full * m + k].0);
                    lane[i] + lane[i + LANES / 2]
                };
                jacobian[n * m + k] = -2.0 * value;
            }
        }
    }
}

/// Lanes of a pixel one pass of [`apply_kernel`] accumulates (28 ports fit one pass).
const APPLY_TILE: usize = 8;
/// Groups of ports one pass of [`jacobian_kernel`] contracts.
const JACOBIAN_TILE: usize = 4;

impl PortLayout {
    /// The adjoint: `out[k] = sum_n conj(op_nk) v_n` for every (padded) pixel.
    pub fn adjoint(&self, v: &[C64], out: &mut [C64]) {
        assert!(v.len() == self.rows && out.len() == self.pixels);
        // Re(conj(T) v) = Tr vr + Ti vi, Im(conj(T) v) = Tr vi - Ti vr: per lane entry, the
        // weights of its real and imaginary outputs.
        let per_pixel = self.per_pixel();
        let mut to_re = vec![Lane::default(); per_pixel];
        let mut to_im = vec![Lane::default(); per_pixel];
        for (n, z) in v.iter().enumerate() {
            let ((lr, sr), (li, si)) = slots(self.full, n);
            to_re[lr].0[sr] = z.re;
            to_im[lr].0[sr] = z.im;
            to_re[li].0[si] = z.im;
            to_im[li].0[si] = -z.re;
        }
        adjoint_dispatch(&self.lanes, per_pixel, &to_re, &to_im, out);
    }
}

multiversion! {
    fn adjoint_dispatch(lanes: &[Lane], per_pixel: usize, to_re: &[Lane], to_im: &[Lane], out: &mut [C64]) => adjoint_kernel
}

/// Per pixel, the weighted lane sums of the adjoint.
#[inline(always)]
fn adjoint_kernel<const FMA: bool>(lanes: &[Lane], per_pixel: usize, to_re: &[Lane], to_im: &[Lane], out: &mut [C64]) {
    for (o, lanes) in out.iter_mut().zip(lanes.chunks_exact(per_pixel)) {
        let (mut re, mut im) = (Lane::default(), Lane::default());
        for (g, t) in lanes.iter().enumerate() {
            re = re.add_product::<FMA>(t, &to_re[g]);
            im = im.add_product::<FMA>(t, &to_im[g]);
        }
        *o = C64::new(re.0.iter().sum(), im.0.iter().sum());
    }
}

multiversion! {
    fn apply_dispatch(lanes: &[Lane], per_pixel: usize, tile: (usize, usize), cos: &[f64], sin: &[f64], sums: &mut [Lane]) => apply_kernel
}

/// `P += cos_k T_k`, `Q += sin_k T_k` over the lanes `tile` of every pixel, two pixels in
/// flight so that no fused multiply-add waits on another. `sums` is `[P, Q]`, `per_pixel` each.
#[inline(always)]
fn apply_kernel<const FMA: bool>(
    lanes: &[Lane],
    per_pixel: usize,
    (first, last): (usize, usize),
    cos: &[f64],
    sin: &[f64],
    sums: &mut [Lane],
) {
    let width = last - first;
    let zero = Lane::default();
    let (mut p, mut q) = ([[zero; APPLY_TILE]; 2], [[zero; APPLY_TILE]; 2]);
    for ((ops, c2), s2) in lanes
        .chunks_exact(2 * per_pixel)
        .zip(cos.chunks_exact(2))
        .zip(sin.chunks_exact(2))
    {
        for h in 0..2 {
            let tile = &ops[h * per_pixel + first..h * per_pixel + last];
            for (g, t) in tile.iter().enumerate() {
                p[h][g] = p[h][g].add_scaled::<FMA>(t, c2[h]);
                q[h][g] = q[h][g].add_scaled::<FMA>(t, s2[h]);
            }
        }
    }
    for g in 0..width {
        sums[first + g] = p[0][g].plus(p[1][g]);
        sums[per_pixel + first + g] = q[0][g].plus(q[1][g]);
    }
}

multiversion! {
    #[allow(clippy::too_many_arguments)]
    fn jacobian_dispatch(
        lanes: &[Lane],
        shape: (usize, usize, usize, usize, usize),
        modes: &[f64],
        cos: &[f64],
        sin: &[f64],
        on_sin: &[Lane],
        on_cos: &[Lane],
        acc: &mut [Lane],
    ) => jacobian_kernel
}

/// Per block of eight pixels: `X` for each pixel and group of ports `first..last` (a full chunk
/// sums its real and imaginary lanes; the packed tail keeps both halves, summed after the
/// contraction), then `acc[g][m] += sum_p Z[m][k0 + p] X[p][g]`.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn jacobian_kernel<const FMA: bool>(
    lanes: &[Lane],
    (full, per_pixel, pixels, first, last): (usize, usize, usize, usize, usize),
    modes: &[f64],
    cos: &[f64],
    sin: &[f64],
    on_sin: &[Lane],
    on_cos: &[Lane],
    acc: &mut [Lane],
) {
    let m = modes.len() / pixels;
    let weight = |lane: &Lane, g: usize, s: f64, c: f64| -> Lane {
        let mut out = [0.0; LANES];
        for l in 0..LANES {
            out[l] = lane.0[l] * crate::simd::madd::<FMA>(on_sin[g].0[l], s, on_cos[g].0[l] * c);
        }
        Lane(out)
    };
    for (b, block) in lanes.chunks_exact(LANES * per_pixel).enumerate() {
        let k0 = b * LANES;
        let mut x = [[Lane::default(); JACOBIAN_TILE]; LANES];
        for (p, xp) in x.iter_mut().enumerate() {
            let ops = &block[p * per_pixel..(p + 1) * per_pixel];
            let (c, s) = (cos[k0 + p], sin[k0 + p]);
            for g in first..last {
                xp[g - first] = if g < full {
                    weight(&ops[2 * g], 2 * g, s, c).plus(weight(&ops[2 * g + 1], 2 * g + 1, s, c))
                } else {
                    weight(&ops[2 * full], 2 * full, s, c)
                };
            }
        }
        for mode in 0..m {
            let z = &modes[mode * pixels + k0..mode * pixels + k0 + LANES];
            for g in first..last {
                let a = &mut acc[g * m + mode];
                let (mut even, mut odd) = (*a, Lane::default());
                for p in (0..LANES).step_by(2) {
                    even = even.add_scaled::<FMA>(&x[p][g - first], z[p]);
                    odd = odd.add_scaled::<FMA>(&x[p + 1][g - first], z[p + 1]);
                }
                *a = even.plus(odd);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        /// Both kernels against the plain sums, for any port count (tails, tiles) and pixel count.
        #[test]
        fn kernels_match_plain_sums(rows in 1usize..45, pixels in 1usize..40, modes in 1usize..5, seed in 0u64..1000) {
            let value = |i: usize, salt: f64| ((i as f64 + 1.0) * (seed as f64 + salt)).sin();
            let op: Vec<C64> = (0..rows * pixels).map(|i| C64::new(value(i, 0.3), value(i, 0.7))).collect();
            let active: Vec<usize> = (0..pixels).collect();
            let weight: Vec<f64> = (0..pixels).map(|k| 0.5 + value(k, 0.1).abs()).collect();
            let layout = PortLayout::new(&op, rows, pixels, &active, &weight);
            let padded = layout.pixels;
            let phase: Vec<f64> = (0..padded).map(|k| if k < pixels { 3.0 * value(k, 0.9) } else { 0.0 }).collect();
            let (cos, sin): (Vec<f64>, Vec<f64>) = phase.iter().map(|p| (p.cos(), p.sin())).unzip();
            let z: Vec<f64> = (0..modes * padded).map(|i| if i % padded < pixels { value(i, 0.5) } else { 0.0 }).collect();
            let mut v = vec![C64::default(); rows];
            layout.apply(&cos, &sin, &mut v);
            let mut adjoint = vec![C64::default(); padded];
            layout.adjoint(&v, &mut adjoint);
            for k in 0..pixels {
                let want: C64 = (0..rows).map(|n| (op[n * pixels + k] * weight[k]).conj() * v[n]).sum();
                prop_assert!((adjoint[k] - want).norm() < 1e-12 * (1.0 + want.norm()));
            }
            let mut jac = vec![0.0; rows * modes];
            layout.jacobian(&z, &cos, &sin, &v, &mut jac);
            for n in 0..rows {
                let u = |k: usize| C64::new(cos[k], sin[k]);
                let want: C64 = (0..pixels).map(|k| op[n * pixels + k] * weight[k] * u(k)).sum();
                prop_assert!((v[n] - want).norm() < 1e-12 * (1.0 + want.norm()));
                for m in 0..modes {
                    let j: f64 = -2.0 * (0..pixels).map(|k| (v[n].conj() * op[n * pixels + k] * weight[k] * u(k)).im * z[m * padded + k]).sum::<f64>();
                    prop_assert!((jac[n * modes + m] - j).abs() < 1e-11 * (1.0 + j.abs()), "n {} m {}: {} vs {}", n, m, jac[n * modes + m], j);
                }
            }
        }
    }
}
