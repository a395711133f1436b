//! Branch-free `atan2`, so that a loop over the lanes of a [`crate::simd::Lane`] vectorises: the
//! arctangent of every pupil pixel is the costliest scalar work of a Gerchberg-Saxton iteration.
//!
//! The ratio `t = min(|x|, |y|) / max(|x|, |y|)` is folded by `atan t = pi/4 + atan((t-1)/(t+1))`
//! above `tan(pi/8)`, so that fdlibm's minimax kernel of `s_atan.c` (valid for `|t| < 7/16`)
//! applies to `|t| <= tan(pi/8)`; the octant is restored with two-part constants. About 1 ulp
//! for finite arguments; `atan2(0, 0)` is 0 whatever the signs.

// The constants are fdlibm's published digits, kept as published.
#![allow(clippy::excessive_precision)]

use std::f64::consts::{FRAC_PI_2, FRAC_PI_4, PI};

use crate::simd::madd;

/// Ratios above `tan(pi/8)` are folded.
const TAN_PI_8: f64 = 0.414_213_562_373_095_048_80;
/// The rounding errors of `FRAC_PI_4`, `FRAC_PI_2` and `PI` (fdlibm's low parts).
const PI_4_LO: f64 = 3.061_616_997_868_383_017_93e-17;
const PI_2_LO: f64 = 6.123_233_995_736_766_035_87e-17;
const PI_LO: f64 = 1.224_646_799_147_353_177_20e-16;
/// fdlibm's minimax coefficients of `(x - atan x) / x^3` in `x^2`.
const AT: [f64; 11] = [
    3.333_333_333_333_293_180_27e-1,
    -1.999_999_999_987_648_324_76e-1,
    1.428_571_427_250_346_637_11e-1,
    -1.111_111_040_546_235_578_80e-1,
    9.090_887_133_436_506_561_96e-2,
    -7.691_876_205_044_829_994_95e-2,
    6.661_073_137_387_531_206_69e-2,
    -5.833_570_133_790_573_486_45e-2,
    4.976_877_994_615_932_360_17e-2,
    -3.653_157_274_421_691_552_70e-2,
    1.628_582_011_536_578_236_23e-2,
];

/// `atan2(y, x)` in `[-pi, pi]` for finite arguments, without branches.
#[inline(always)]
pub(crate) fn atan2<const FMA: bool>(y: f64, x: f64) -> f64 {
    let (ax, ay) = (x.abs(), y.abs());
    let swap = ay > ax;
    let (low, high) = if swap { (ax, ay) } else { (ay, ax) };
    let fold = low > TAN_PI_8 * high;
    let (num, den) = if fold { (low - high, low + high) } else { (low, high) };
    // `den` is zero only at the origin, where `num` is too.
    let t = num / if den > 0.0 { den } else { 1.0 };
    let z = t * t;
    let w = z * z;
    let odd = z * madd::<FMA>(
        w,
        madd::<FMA>(
            w,
            madd::<FMA>(w, madd::<FMA>(w, madd::<FMA>(w, AT[10], AT[8]), AT[6]), AT[4]),
            AT[2],
        ),
        AT[0],
    );
    let even = w * madd::<FMA>(
        w,
        madd::<FMA>(w, madd::<FMA>(w, madd::<FMA>(w, AT[9], AT[7]), AT[5]), AT[3]),
        AT[1],
    );
    let correction = t * (odd + even);
    let mut angle = if fold {
        FRAC_PI_4 - ((correction - PI_4_LO) - t)
    } else {
        t - correction
    };
    if swap {
        angle = FRAC_PI_2 - (angle - PI_2_LO);
    }
    if x < 0.0 {
        angle = PI - (angle - PI_LO);
    }
    angle.copysign(y)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// Both kernels (with and without fused multiply-add) against the standard library.
    fn check(y: f64, x: f64) {
        let want = y.atan2(x);
        for got in [atan2::<false>(y, x), atan2::<true>(y, x)] {
            let ulp = (want.abs().next_up() - want.abs()).max(f64::MIN_POSITIVE);
            assert!(
                (got - want).abs() <= 2.0 * ulp,
                "atan2({y}, {x}) = {got} vs {want}: {} ulp",
                (got - want).abs() / ulp
            );
        }
    }

    #[test]
    fn matches_std_on_axes_diagonals_and_fold_boundaries() {
        for &(y, x) in &[
            (0.0, 1.0),
            (0.0, -1.0),
            (-0.0, -1.0),
            (1.0, 0.0),
            (-1.0, 0.0),
            (1.0, -0.0),
            (1.0, 1.0),
            (-1.0, -1.0),
            (1e-300, 1.0),
            (1.0, 1e-300),
            (3e200, -2e200),
        ] {
            check(y, x);
        }
        let edge = TAN_PI_8;
        for r in [
            edge,
            edge.next_up(),
            edge.next_down(),
            1.0f64.next_down(),
            1.0f64.next_up(),
        ] {
            for (sy, sx) in [(1.0, 1.0), (1.0, -1.0), (-1.0, 1.0), (-1.0, -1.0)] {
                check(sy * r, sx);
                check(sy, sx * r);
            }
        }
        // The origin gives 0 (libm: +-pi for a negative zero x).
        for (y, x) in [(0.0, 0.0), (-0.0, 0.0), (0.0, -0.0), (-0.0, -0.0)] {
            assert_eq!(atan2::<true>(y, x), 0.0);
        }
    }

    proptest! {
        #[test]
        fn matches_std_on_random_arguments(y in -10.0f64..10.0, x in -10.0f64..10.0, scale in -30i32..30) {
            let s = 2f64.powi(scale);
            check(y * s, x * s);
            check(y, x * s);
        }
    }
}
