//! The passes of a Gerchberg-Saxton iteration on the collapsed model, over the active pupil
//! pixels in blocks of eight, the pixels in the lanes ([`GsLayout`]: per block the `M` modes
//! `Z_m`, and the real and the imaginary parts of `T_nk a_k` for each port, one [`Lane`] each),
//! so that every sum runs across blocks in whole lanes and is reduced once at the end:
//!
//! - forward: `phi = sum_m c_m Z_m`, `u = exp(i phi)` (kept per block), then `v = T u`;
//! - back: `w = T^H r` and `q = w conj(u)` per block (over `u`), then `dphi = arg q` by the
//!   vectorised [`crate::atan2`] and `s_m = sum_k Z_mk dphi_k`.
//!
//! Ports are padded to an even count with zeros, pixels to a multiple of eight (`dphi = 0` there).

// Lane loops index several arrays in step: the form the vectoriser reads best.
#![allow(clippy::needless_range_loop)]

use num_complex::Complex64 as C64;

use crate::atan2::atan2;
use crate::simd::{LANES, Lane, madd, multiversion};
use crate::sincos::sin_cos_kernel;

/// Ports are padded to a multiple of this: the back pass takes them two at a time.
const PORT_GROUP: usize = 2;

/// Modes and operator by blocks of pixels (see the module notes).
#[derive(Debug, Clone)]
pub(crate) struct GsLayout {
    modes: usize,
    rows: usize,
    /// Ports padded to a multiple of [`PORT_GROUP`].
    padded_rows: usize,
    /// `[blocks x M]` mode lanes.
    z: Vec<Lane>,
    /// `[blocks x 2 padded_rows]` operator lanes, real then imaginary part of each port.
    t: Vec<Lane>,
}

/// Per-solve buffers of the passes: the phasor per block and the lane sums.
#[derive(Debug, Clone)]
pub(crate) struct GsScratch {
    cos: Vec<Lane>,
    sin: Vec<Lane>,
    sums: Vec<Lane>,
    /// Weights of the operator lanes in the back pass, `[2 x 2N]` (padded ports: zero).
    weights: Vec<Lane>,
}

impl GsLayout {
    /// From the modes on the active pixels, mode-major `[M x K]` with `K` a multiple of
    /// [`LANES`], and the weighted operator `op(n, k) = T_nk a_k` for `rows` ports and the `K`
    /// pixels (zero on the padding).
    pub(crate) fn new(modes: &[f64], n_modes: usize, rows: usize, op: impl Fn(usize, usize) -> C64) -> Self {
        let pixels = modes.len() / n_modes;
        assert!(pixels % LANES == 0 && modes.len() == n_modes * pixels);
        let padded_rows = rows.div_ceil(PORT_GROUP) * PORT_GROUP;
        let blocks = pixels / LANES;
        let mut z = vec![Lane::default(); blocks * n_modes];
        let mut t = vec![Lane::default(); blocks * 2 * padded_rows];
        for b in 0..blocks {
            for l in 0..LANES {
                let k = b * LANES + l;
                for m in 0..n_modes {
                    z[b * n_modes + m].0[l] = modes[m * pixels + k];
                }
                for n in 0..rows {
                    let value = op(n, k);
                    t[(b * padded_rows + n) * 2].0[l] = value.re;
                    t[(b * padded_rows + n) * 2 + 1].0[l] = value.im;
                }
            }
        }
        Self {
            modes: n_modes,
            rows,
            padded_rows,
            z,
            t,
        }
    }

    /// Buffers for [`Self::forward`] and [`Self::back`].
    pub(crate) fn scratch(&self) -> GsScratch {
        let blocks = self.z.len() / self.modes;
        GsScratch {
            cos: vec![Lane::default(); blocks],
            sin: vec![Lane::default(); blocks],
            sums: vec![Lane::default(); (2 * self.padded_rows).max(self.modes)],
            weights: vec![Lane::default(); 4 * self.padded_rows],
        }
    }

    /// Port amplitudes `v = T exp(i sum_m c_m Z_m)` into `v` (`N`); the phasor stays in `scratch`.
    pub(crate) fn forward(&self, coefficients: &[f64], scratch: &mut GsScratch, v: &mut [C64]) {
        assert!(coefficients.len() == self.modes && v.len() == self.rows);
        let sums = &mut scratch.sums[..2 * self.padded_rows];
        forward_dispatch(
            (&self.z, &self.t),
            self.rows,
            coefficients,
            &mut scratch.cos,
            &mut scratch.sin,
            sums,
        );
        for (o, pair) in v.iter_mut().zip(sums.chunks_exact(2)) {
            *o = C64::new(pair[0].0.iter().sum(), pair[1].0.iter().sum());
        }
    }

    /// `s_m = sum_k Z_mk arg(w_k conj(u_k))`, `w = T^H r`, for the residual port fields `r` (`N`)
    /// and the phasor `u` of the last [`Self::forward`] in `scratch`.
    pub(crate) fn back(&self, r: &[C64], scratch: &mut GsScratch, s: &mut [f64]) {
        assert!(r.len() == self.rows && s.len() == self.modes);
        // Re(conj(T) r) = Tr rr + Ti ri, Im(conj(T) r) = Tr ri - Ti rr.
        let (to_re, to_im) = scratch.weights.split_at_mut(2 * self.padded_rows);
        for (n, z) in r.iter().enumerate() {
            to_re[2 * n] = Lane([z.re; LANES]);
            to_re[2 * n + 1] = Lane([z.im; LANES]);
            to_im[2 * n] = Lane([z.im; LANES]);
            to_im[2 * n + 1] = Lane([-z.re; LANES]);
        }
        adjoint_dispatch(&self.t, &scratch.weights, &mut scratch.cos, &mut scratch.sin);
        let sums = &mut scratch.sums[..self.modes];
        project_dispatch(&self.z, &scratch.cos, &scratch.sin, sums);
        for (o, lane) in s.iter_mut().zip(sums.iter()) {
            *o = lane.0.iter().sum();
        }
    }
}

multiversion! {
    fn forward_dispatch(operator: (&[Lane], &[Lane]), rows: usize, coefficients: &[f64], cos: &mut [Lane], sin: &mut [Lane], sums: &mut [Lane]) => forward_kernel
}

/// [`FORWARD_TILE`] ports at a time in local sums, `Re v_n += Tr c - Ti s`, `Im v_n += Tr s + Ti c`
/// over the blocks, into `sums` `[re, im]` a port; the first tile's sweep also forms each block's
/// phase, its cosine and sine (stored for the others and the back pass).
#[inline(always)]
fn forward_kernel<const FMA: bool>(
    (z, t): (&[Lane], &[Lane]),
    rows: usize,
    coefficients: &[f64],
    cos: &mut [Lane],
    sin: &mut [Lane],
    sums: &mut [Lane],
) {
    let modes = coefficients.len();
    let stride = t.len() / cos.len();
    for first in (0..rows).step_by(FORWARD_TILE) {
        let width = FORWARD_TILE.min(rows - first);
        let mut acc = [[Lane::default(); 2]; FORWARD_TILE];
        for (b, block) in t.chunks_exact(stride).enumerate() {
            if first == 0 {
                let mut phase = Lane::default();
                for (zm, &cm) in z[b * modes..(b + 1) * modes].iter().zip(coefficients) {
                    phase = phase.add_scaled::<FMA>(zm, cm);
                }
                sin_cos_kernel::<FMA>(&phase.0, &mut cos[b].0, &mut sin[b].0);
            }
            let (c, s) = (&cos[b], &sin[b]);
            let minus_s = Lane(s.0.map(|v| -v));
            let tile = &block[2 * first..2 * (first + width)];
            // Indexed, not zipped: the bounds check keeps LLVM from vectorising this loop across
            // ports (gathers) instead of across the lanes.
            for (g, pair) in tile.chunks_exact(2).enumerate() {
                let (tr, ti) = (&pair[0], &pair[1]);
                acc[g][0] = acc[g][0].add_product::<FMA>(tr, c).add_product::<FMA>(ti, &minus_s);
                acc[g][1] = acc[g][1].add_product::<FMA>(tr, s).add_product::<FMA>(ti, c);
            }
        }
        for (g, a) in acc.iter().take(width).enumerate() {
            sums[2 * (first + g)] = a[0];
            sums[2 * (first + g) + 1] = a[1];
        }
    }
}

/// Ports a forward sweep accumulates at once.
const FORWARD_TILE: usize = 10;

multiversion! {
    fn adjoint_dispatch(t: &[Lane], weights: &[Lane], cos: &mut [Lane], sin: &mut [Lane]) => adjoint_kernel
}

/// Per block `w = T^H r` as lane sums of the operator lanes times their weights (`weights`
/// `[2 x 2N]`: the real output's, then the imaginary output's; eight independent sums), and
/// `q = w conj(u)` written over the phasor `u = cos + i sin`.
#[inline(always)]
fn adjoint_kernel<const FMA: bool>(t: &[Lane], weights: &[Lane], cos: &mut [Lane], sin: &mut [Lane]) {
    let (to_re, to_im) = weights.split_at(weights.len() / 2);
    for ((block, c), s) in t.chunks_exact(to_re.len()).zip(cos.iter_mut()).zip(sin.iter_mut()) {
        let zero = Lane::default();
        let (mut re, mut im) = ([zero; 4], [zero; 4]);
        for ((t, wr), wi) in block
            .chunks_exact(4)
            .zip(to_re.chunks_exact(4))
            .zip(to_im.chunks_exact(4))
        {
            for j in 0..4 {
                re[j] = re[j].add_product::<FMA>(&t[j], &wr[j]);
                im[j] = im[j].add_product::<FMA>(&t[j], &wi[j]);
            }
        }
        let wr = re[0].plus(re[1]).plus(re[2].plus(re[3]));
        let wi = im[0].plus(im[1]).plus(im[2].plus(im[3]));
        for l in 0..LANES {
            let (cu, su) = (c.0[l], s.0[l]);
            c.0[l] = madd::<FMA>(wr.0[l], cu, wi.0[l] * su);
            s.0[l] = madd::<FMA>(wi.0[l], cu, -(wr.0[l] * su));
        }
    }
}

multiversion! {
    fn project_dispatch(z: &[Lane], q_re: &[Lane], q_im: &[Lane], sums: &mut [Lane]) => project_kernel
}

/// Per block `dphi = atan2(Im q, Re q)`, `sums_m += Z_m dphi`.
#[inline(always)]
fn project_kernel<const FMA: bool>(z: &[Lane], q_re: &[Lane], q_im: &[Lane], sums: &mut [Lane]) {
    let modes = z.len() / q_re.len();
    sums.fill(Lane::default());
    for ((zb, q_re), q_im) in z.chunks_exact(modes).zip(q_re).zip(q_im) {
        let mut dphi = Lane::default();
        for l in 0..LANES {
            dphi.0[l] = atan2::<FMA>(q_im.0[l], q_re.0[l]);
        }
        for (acc, zm) in sums.iter_mut().zip(zb) {
            *acc = acc.add_product::<FMA>(zm, &dphi);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        /// Both passes against the plain sums, for any port and pixel count (padding, groups).
        #[test]
        fn passes_match_plain_sums(rows in 1usize..24, blocks in 1usize..6, modes in 1usize..5, seed in 0u64..1000) {
            let value = |i: usize, salt: f64| ((i as f64 + 1.0) * (seed as f64 + salt)).sin();
            let pixels = blocks * LANES;
            let z: Vec<f64> = (0..modes * pixels).map(|i| value(i, 0.5)).collect();
            let op = |n: usize, k: usize| C64::new(value(n * pixels + k, 0.3), value(n * pixels + k, 0.7));
            let layout = GsLayout::new(&z, modes, rows, op);
            let mut scratch = layout.scratch();
            let c: Vec<f64> = (0..modes).map(|m| value(m, 0.9)).collect();
            let mut v = vec![C64::default(); rows];
            layout.forward(&c, &mut scratch, &mut v);
            let u: Vec<C64> = (0..pixels)
                .map(|k| C64::from_polar(1.0, (0..modes).map(|m| c[m] * z[m * pixels + k]).sum()))
                .collect();
            for n in 0..rows {
                let want: C64 = (0..pixels).map(|k| op(n, k) * u[k]).sum();
                prop_assert!((v[n] - want).norm() < 1e-12 * (1.0 + want.norm()));
            }
            let r: Vec<C64> = (0..rows).map(|n| C64::new(value(n, 0.2), value(n, 0.4))).collect();
            let mut s = vec![0.0; modes];
            layout.back(&r, &mut scratch, &mut s);
            let dphi: Vec<f64> = (0..pixels)
                .map(|k| {
                    let w: C64 = (0..rows).map(|n| op(n, k).conj() * r[n]).sum();
                    (w * u[k].conj()).arg()
                })
                .collect();
            for m in 0..modes {
                let want: f64 = (0..pixels).map(|k| z[m * pixels + k] * dphi[k]).sum();
                prop_assert!((s[m] - want).abs() < 1e-11 * (1.0 + want.abs()), "mode {}: {} vs {}", m, s[m], want);
            }
        }
    }
}
