//! A modal deformable mirror whose influence functions are Zernike modes (the paper's
//! 20 x 20-actuator DM "defined in modal space over the Zernike modes": about 300 modes).
//! Commands are the wavefront it adds in radians per mode (unit-RMS Zernikes, Noll 2 onwards:
//! piston is invisible to every sensor).
//!
//! The mirror's phase is evaluated, not looked up: grouping the modes by azimuthal order `m`,
//! `sum_j c_j Z_j = sum_m Re[(a_m(rho) - i b_m(rho)) (rho e^{i theta})^m]` with `a_m`, `b_m` the
//! commanded combinations of the Jacobi polynomials `P_k^(0,m)(2 rho^2 - 1)` of
//! `R_n^m(rho) = rho^m P_k^(0,m)(2 rho^2 - 1)`, `k = (n - m) / 2` (Abramowitz & Stegun 22.7.1),
//! summed by their three-term recurrence. For 300 modes a frame costs about 170 recurrence steps
//! a pixel, from vector registers, instead of reading 300 stored mode maps.

use lantern_model::simd::madd;
use lantern_model::zernike::noll_to_nm;
use rayon::prelude::*;

use crate::error::{Result, parameter_error};
use crate::pupil::Pupil;

/// First Noll index the mirror drives (tip).
pub const FIRST_NOLL: usize = 2;

/// Pixels whose recurrences run together, their state held in vector registers.
const BLOCK: usize = 32;

/// Pixels a parallel task evaluates, block by block.
const TASK: usize = 1024;

/// One commanded mode: where its coefficient goes.
#[derive(Debug, Clone, Copy)]
struct ModeSlot {
    /// Index of `(m, k)` in the recurrence table.
    pair: usize,
    /// `sin(m theta)` (else `cos`).
    sine: bool,
    /// `sqrt(n + 1)`, times `sqrt(2)` for `m != 0`: unit RMS over the disk.
    norm: f64,
}

/// Zernike influence functions of the active pupil pixels, evaluated by recurrence.
#[derive(Debug, Clone)]
pub struct ModalDm {
    n_modes: usize,
    slots: Vec<ModeSlot>,
    /// Start of each azimuthal order's pairs `(m, k = 0, 1, ..)` in `recurrence`; one past the
    /// last order at the end.
    order_starts: Vec<usize>,
    /// `[alpha, gamma, delta]` of `P_k = (alpha x + gamma) P_{k-1} - delta P_{k-2}` (at `k = 0`,
    /// `P_0 = 1`, the entry only keeps the table aligned).
    recurrence: Vec<[f64; 3]>,
    /// Per active pixel, padded to whole blocks: `x = 2 rho^2 - 1` and `rho e^{i theta}`.
    x: Vec<f64>,
    z_re: Vec<f64>,
    z_im: Vec<f64>,
    active: Vec<usize>,
    pixels: usize,
}

impl ModalDm {
    /// The modes Noll 2 .. `n_modes + 1` on `pupil`.
    pub fn new(pupil: &Pupil, n_modes: usize) -> Result<Self> {
        if n_modes == 0 || n_modes > 2000 {
            return Err(parameter_error("dm", "modes", n_modes, "1 to 2000"));
        }
        let orders: Vec<(usize, i64)> = (FIRST_NOLL..FIRST_NOLL + n_modes).map(noll_to_nm).collect();
        let n_max = orders.iter().map(|&(n, _)| n).max().unwrap_or(0);
        let mut order_starts = vec![0];
        let mut recurrence = Vec::new();
        for m in 0..=n_max {
            let beta = m as f64;
            for k in 0..=(n_max - m) / 2 {
                recurrence.push(match k {
                    0 => [0.0, 1.0, 0.0],
                    1 => [(beta + 2.0) / 2.0, -beta / 2.0, 0.0],
                    _ => {
                        let kf = k as f64;
                        let s = 2.0 * kf + beta;
                        let a1 = 2.0 * kf * (kf + beta) * (s - 2.0);
                        let a3 = 2.0 * (kf - 1.0) * (kf + beta - 1.0) * s;
                        [(s - 1.0) * s * (s - 2.0) / a1, -(s - 1.0) * beta * beta / a1, a3 / a1]
                    }
                });
            }
            order_starts.push(recurrence.len());
        }
        let slots = orders
            .iter()
            .map(|&(n, m)| {
                let ma = m.unsigned_abs() as usize;
                let azimuthal = if ma == 0 { 1.0 } else { std::f64::consts::SQRT_2 };
                ModeSlot {
                    pair: order_starts[ma] + (n - ma) / 2,
                    sine: m < 0,
                    norm: (n as f64 + 1.0).sqrt() * azimuthal,
                }
            })
            .collect();
        let padded = pupil.active.len().div_ceil(BLOCK) * BLOCK;
        let (mut x, mut z_re, mut z_im) = (vec![0.0; padded], vec![0.0; padded], vec![0.0; padded]);
        let (n, scale) = (pupil.grid.nx, 2.0 / pupil.spec.diameter_m);
        for (i, &p) in pupil.active.iter().enumerate() {
            let (u, v) = (pupil.grid.x(p % n) * scale, pupil.grid.y(p / n) * scale);
            (x[i], z_re[i], z_im[i]) = (2.0 * (u * u + v * v) - 1.0, u, v);
        }
        Ok(Self {
            n_modes,
            slots,
            order_starts,
            recurrence,
            x,
            z_re,
            z_im,
            active: pupil.active.clone(),
            pixels: pupil.amplitude.len(),
        })
    }

    /// Number of modes (commands).
    pub fn n_modes(&self) -> usize {
        self.n_modes
    }

    /// Noll indices of the modes.
    pub fn nolls(&self) -> std::ops::Range<usize> {
        FIRST_NOLL..FIRST_NOLL + self.n_modes
    }

    /// Mirror phase `sum_k c_k Z_k` (radians) on the whole pupil grid (zero outside).
    pub fn phase_into(&self, commands: &[f64], phase: &mut [f64]) {
        assert_eq!(commands.len(), self.n_modes, "DM commands");
        assert_eq!(phase.len(), self.pixels, "DM phase grid");
        // Each pair (m, k)'s coefficients of cos(m theta) and sin(m theta).
        let pairs = self.recurrence.len();
        let mut coefficients = vec![0.0; 2 * pairs];
        for (slot, &c) in self.slots.iter().zip(commands) {
            coefficients[slot.pair + pairs * usize::from(slot.sine)] += c * slot.norm;
        }
        let (cosine, sine) = coefficients.split_at(pairs);
        // Each azimuthal order's recurrence runs up to its highest commanded radial order.
        let pairs = self
            .order_starts
            .windows(2)
            .map(|w| {
                let last = (w[0]..w[1]).rev().find(|&q| cosine[q] != 0.0 || sine[q] != 0.0);
                last.map(|last| w[0]..=last)
            })
            .collect();
        let orders = Orders {
            pairs,
            recurrence: &self.recurrence,
            cosine,
            sine,
        };
        let mut on_active = vec![0.0f64; self.x.len()];
        on_active.par_chunks_mut(TASK).enumerate().for_each(|(task, out)| {
            let at = task * TASK..task * TASK + out.len();
            let pixels = [&self.x[at.clone()], &self.z_re[at.clone()], &self.z_im[at]];
            phase_blocks(&orders, pixels, out);
        });
        phase.fill(0.0);
        for (&p, v) in self.active.iter().zip(on_active) {
            phase[p] = v;
        }
    }
}

/// The recurrence table and one frame's coefficients, by azimuthal order.
struct Orders<'a> {
    /// Each order's pairs `(m, 0) ..= (m, k)` up to its last commanded one (`None`: the order is
    /// not commanded).
    pairs: Vec<Option<std::ops::RangeInclusive<usize>>>,
    recurrence: &'a [[f64; 3]],
    cosine: &'a [f64],
    sine: &'a [f64],
}

lantern_model::multiversion! {
    /// The mirror's phase on whole blocks of pixels (`[x, Re z, Im z]`).
    fn phase_blocks(orders: &Orders, pixels: [&[f64]; 3], out: &mut [f64]) => phase_blocks_kernel
}

#[inline(always)]
fn phase_blocks_kernel<const FMA: bool>(orders: &Orders, [x, z_re, z_im]: [&[f64]; 3], out: &mut [f64]) {
    debug_assert_eq!(out.len() % BLOCK, 0, "pixels come padded to whole blocks");
    for (b, out) in out.chunks_exact_mut(BLOCK).enumerate() {
        let at = b * BLOCK..(b + 1) * BLOCK;
        block_phase::<FMA>(orders, [&x[at.clone()], &z_re[at.clone()], &z_im[at]], out);
    }
}

/// The mirror's phase on one block of pixels.
#[inline(always)]
fn block_phase<const FMA: bool>(orders: &Orders, [x, z_re, z_im]: [&[f64]; 3], out: &mut [f64]) {
    let (x, z_re, z_im) = (&x[..BLOCK], &z_re[..BLOCK], &z_im[..BLOCK]);
    let (mut w_re, mut w_im) = ([1.0; BLOCK], [0.0; BLOCK]);
    let mut total = [0.0; BLOCK];
    let (mut p, mut p_prev) = ([0.0; BLOCK], [0.0; BLOCK]);
    let (mut sum_cos, mut sum_sin) = ([0.0; BLOCK], [0.0; BLOCK]);
    for pairs in &orders.pairs {
        if let Some(pairs) = pairs {
            let (first, last) = (*pairs.start(), *pairs.end());
            p.fill(1.0);
            p_prev.fill(0.0);
            sum_cos.fill(orders.cosine[first]);
            sum_sin.fill(orders.sine[first]);
            for q in first + 1..=last {
                let coefficients = [orders.cosine[q], orders.sine[q]];
                let step = orders.recurrence[q];
                recurrence_step::<FMA>(step, coefficients, x, &mut p, &mut p_prev, [&mut sum_cos, &mut sum_sin]);
            }
            // Re[(a - i b) w] with w = z^m: a Re w + b Im w.
            for i in 0..BLOCK {
                total[i] = madd::<FMA>(sum_cos[i], w_re[i], madd::<FMA>(sum_sin[i], w_im[i], total[i]));
            }
        }
        for i in 0..BLOCK {
            let re = madd::<FMA>(w_re[i], z_re[i], -(w_im[i] * z_im[i]));
            w_im[i] = madd::<FMA>(w_re[i], z_im[i], w_im[i] * z_re[i]);
            w_re[i] = re;
        }
    }
    out.copy_from_slice(&total[..out.len()]);
}

/// One step `P_k = (alpha x + gamma) P_{k-1} - delta P_{k-2}` over a block, adding `c P_k` to the
/// cosine and sine sums.
#[inline(always)]
fn recurrence_step<const FMA: bool>(
    [alpha, gamma, delta]: [f64; 3],
    [c_cos, c_sin]: [f64; 2],
    x: &[f64],
    p: &mut [f64; BLOCK],
    p_prev: &mut [f64; BLOCK],
    [sum_cos, sum_sin]: [&mut [f64; BLOCK]; 2],
) {
    let x = &x[..BLOCK];
    for i in 0..BLOCK {
        let next = madd::<FMA>(madd::<FMA>(alpha, x[i], gamma), p[i], -(delta * p_prev[i]));
        p_prev[i] = p[i];
        p[i] = next;
        sum_cos[i] = madd::<FMA>(c_cos, next, sum_cos[i]);
        sum_sin[i] = madd::<FMA>(c_sin, next, sum_sin[i]);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pupil::TelescopeSpec;
    use lantern_model::zernike::zernike;

    #[test]
    fn phase_is_the_weighted_sum_of_zernikes() {
        // A hard-edged aperture: the reference below is zero outside the disk, where a
        // supersampled edge pixel's centre can lie.
        let pupil = Pupil::new(TelescopeSpec {
            pupil_pixels: 32,
            aperture_supersampling: 1,
            ..TelescopeSpec::default()
        })
        .unwrap();
        let dm = ModalDm::new(&pupil, 300).unwrap();
        let commands: Vec<f64> = (0..300).map(|k| 0.01 * (k % 37) as f64 - 0.17).collect();
        let mut phase = vec![0.0; pupil.amplitude.len()];
        dm.phase_into(&commands, &mut phase);
        let d = pupil.spec.diameter_m;
        for (i, &p) in phase.iter().enumerate() {
            let (x, y) = (pupil.grid.x(i % 32), pupil.grid.y(i / 32));
            let want: f64 = if pupil.amplitude[i] > 0.0 {
                commands
                    .iter()
                    .enumerate()
                    .map(|(k, c)| c * zernike(k + 2, d, x, y))
                    .sum()
            } else {
                0.0
            };
            assert!((p - want).abs() < 1e-12, "pixel {i}: {p} vs {want}");
        }
    }

    #[test]
    fn refuses_no_modes() {
        let pupil = Pupil::new(TelescopeSpec::default()).unwrap();
        assert!(ModalDm::new(&pupil, 0).is_err());
    }
}
