//! Vectorised `sin` and `cos` of a slice of phases: the `exp(i phi)` of every pupil pixel is the
//! costliest scalar work of a forward-model call, and libm's one-at-a-time calls dominate it.
//!
//! Cody-Waite reduction by `pi/2` in three parts (exact products for quadrants below 2^20),
//! then fdlibm's minimax kernels `__kernel_sin` / `__kernel_cos` on `[-pi/4, pi/4]`: about 1 ulp,
//! branch-free so the compiler vectorises it. Phases beyond `REDUCTION_LIMIT` radians, or not
//! finite, take the standard library's path.

// The constants are fdlibm's published digits, kept as published.
#![allow(clippy::excessive_precision)]

/// Largest |phase| (rad) reduced by the fast path.
const REDUCTION_LIMIT: f64 = 1.0e5;
/// 1.5 * 2^52: adding and subtracting it rounds to the nearest integer.
const ROUNDING_MAGIC: f64 = 6_755_399_441_055_744.0;
const PIO2_1: f64 = 1.570_796_326_734_125_614_17e0;
const PIO2_2: f64 = 6.077_100_506_303_965_976_60e-11;
const PIO2_3: f64 = 2.022_266_248_711_166_455_80e-21;
const S: [f64; 6] = [
    -1.666_666_666_666_663_243_48e-1,
    8.333_333_333_322_489_461_24e-3,
    -1.984_126_982_985_794_931_34e-4,
    2.755_731_370_707_006_767_89e-6,
    -2.505_076_025_340_686_341_95e-8,
    1.589_690_995_211_550_102_21e-10,
];
const C: [f64; 6] = [
    4.166_666_666_666_660_190_37e-2,
    -1.388_888_888_887_410_957_49e-3,
    2.480_158_728_947_672_941_78e-5,
    -2.755_731_435_139_066_330_35e-7,
    2.087_572_321_298_174_827_90e-9,
    -1.135_964_755_778_819_482_65e-11,
];

use crate::simd::{madd, multiversion};

multiversion! {
    /// `cos_out[i] = cos(phase[i])`, `sin_out[i] = sin(phase[i])`, for slices of equal length.
    pub fn sin_cos_slice(phase: &[f64], cos_out: &mut [f64], sin_out: &mut [f64]) => sin_cos_checked
}

#[inline(always)]
fn sin_cos_checked<const FMA: bool>(phase: &[f64], cos_out: &mut [f64], sin_out: &mut [f64]) {
    assert!(phase.len() == cos_out.len() && phase.len() == sin_out.len());
    sin_cos_kernel::<FMA>(phase, cos_out, sin_out);
    fix_up_large(phase, cos_out, sin_out);
}

/// The branch-free reduction and polynomials, one element at a time (the compiler vectorises).
#[inline(always)]
pub(crate) fn sin_cos_kernel<const FMA: bool>(phase: &[f64], cos_out: &mut [f64], sin_out: &mut [f64]) {
    for ((&x, c_out), s_out) in phase.iter().zip(cos_out.iter_mut()).zip(sin_out.iter_mut()) {
        let t = madd::<FMA>(x, std::f64::consts::FRAC_2_PI, ROUNDING_MAGIC);
        let quadrant = t.to_bits();
        let q = t - ROUNDING_MAGIC;
        // The products q * PIO2_i are exact (each part has 33 significant bits), so fusing
        // them changes nothing.
        let r = ((x - q * PIO2_1) - q * PIO2_2) - q * PIO2_3;
        let z = r * r;
        let ps = madd::<FMA>(
            z,
            madd::<FMA>(
                z,
                madd::<FMA>(z, madd::<FMA>(z, madd::<FMA>(z, S[5], S[4]), S[3]), S[2]),
                S[1],
            ),
            S[0],
        );
        let pc = madd::<FMA>(
            z,
            madd::<FMA>(
                z,
                madd::<FMA>(z, madd::<FMA>(z, madd::<FMA>(z, C[5], C[4]), C[3]), C[2]),
                C[1],
            ),
            C[0],
        );
        let sin_r = madd::<FMA>(r * z, ps, r);
        let cos_r = madd::<FMA>(z * z, pc, madd::<FMA>(-0.5, z, 1.0));
        let odd = quadrant & 1 == 1;
        let (s, c) = if odd { (cos_r, sin_r) } else { (sin_r, cos_r) };
        // sin changes sign in quadrants 2, 3; cos in quadrants 1, 2.
        *s_out = f64::from_bits(s.to_bits() ^ ((quadrant & 2) << 62));
        *c_out = f64::from_bits(c.to_bits() ^ (((quadrant + 1) & 2) << 62));
    }
}

/// Recomputes, with the standard library, the entries that the fast path may not reduce.
fn fix_up_large(phase: &[f64], cos_out: &mut [f64], sin_out: &mut [f64]) {
    let limit_bits = REDUCTION_LIMIT.to_bits();
    let largest = phase.iter().map(|x| x.to_bits() & !(1 << 63)).max().unwrap_or(0);
    if largest <= limit_bits {
        return;
    }
    for (i, &x) in phase.iter().enumerate() {
        if x.is_nan() || x.abs() > REDUCTION_LIMIT {
            (sin_out[i], cos_out[i]) = x.sin_cos();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn check(xs: &[f64]) {
        let mut c = vec![0.0; xs.len()];
        let mut s = vec![0.0; xs.len()];
        sin_cos_slice(xs, &mut c, &mut s);
        // The baseline kernel (no FMA) too, whatever this processor dispatches to.
        let (mut c0, mut s0) = (vec![0.0; xs.len()], vec![0.0; xs.len()]);
        sin_cos_checked::<false>(xs, &mut c0, &mut s0);
        compare(xs, &c, &s);
        compare(xs, &c0, &s0);
    }

    fn compare(xs: &[f64], c: &[f64], s: &[f64]) {
        for (i, &x) in xs.iter().enumerate() {
            let (ws, wc) = x.sin_cos();
            if ws.is_nan() {
                assert!(s[i].is_nan() && c[i].is_nan());
                continue;
            }
            assert!(
                (s[i] - ws).abs() <= 2.3e-16 * (1.0 + (x.abs() * 1e-5)),
                "sin({x}) = {} vs {ws}",
                s[i]
            );
            assert!(
                (c[i] - wc).abs() <= 2.3e-16 * (1.0 + (x.abs() * 1e-5)),
                "cos({x}) = {} vs {wc}",
                c[i]
            );
        }
    }

    #[test]
    fn matches_libm_on_quadrant_boundaries_and_special_values() {
        let mut xs = vec![
            0.0,
            -0.0,
            1e-300,
            1e5,
            -1e5,
            1e6,
            3e8,
            f64::NAN,
            f64::INFINITY,
            -f64::INFINITY,
        ];
        for k in -40..40 {
            let b = k as f64 * std::f64::consts::FRAC_PI_4;
            xs.extend([b, b.next_up(), b.next_down()]);
        }
        check(&xs);
    }

    proptest! {
        #[test]
        fn matches_libm_on_random_phases(xs in proptest::collection::vec(-2000.0f64..2000.0, 1..300)) {
            check(&xs);
        }
    }
}
