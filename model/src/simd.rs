//! Runtime selection of the instruction set for hot kernels, and the 8-lane vector they use.
//!
//! A kernel is written once, as plain Rust over [`Lane`]s and scalars, generic over whether fused
//! multiply-add is available; [`multiversion!`] compiles it for AVX-512, for AVX2 + FMA and for
//! the baseline, and calls the best one the processor has.

// Lane loops index several arrays in step: the form the vectoriser reads best.
#![allow(clippy::needless_range_loop)]

/// Eight `f64` on one 64-byte line: one AVX-512 register, two AVX2 registers.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
#[repr(C, align(64))]
pub struct Lane(pub [f64; 8]);

/// Lanes per [`Lane`].
pub const LANES: usize = 8;

impl Lane {
    /// `self + a * s`, lane by lane.
    #[inline(always)]
    pub fn add_scaled<const FMA: bool>(self, a: &Lane, s: f64) -> Lane {
        let mut out = self.0;
        for l in 0..LANES {
            out[l] = madd::<FMA>(a.0[l], s, out[l]);
        }
        Lane(out)
    }

    /// `self + a * b`, lane by lane.
    #[inline(always)]
    pub fn add_product<const FMA: bool>(self, a: &Lane, b: &Lane) -> Lane {
        let mut out = self.0;
        for l in 0..LANES {
            out[l] = madd::<FMA>(a.0[l], b.0[l], out[l]);
        }
        Lane(out)
    }

    /// `a * s + b * t`, lane by lane.
    #[inline(always)]
    pub fn combine<const FMA: bool>(a: &Lane, s: f64, b: &Lane, t: f64) -> Lane {
        let mut out = [0.0; LANES];
        for l in 0..LANES {
            out[l] = madd::<FMA>(a.0[l], s, b.0[l] * t);
        }
        Lane(out)
    }

    /// Lane-by-lane sum.
    #[inline(always)]
    pub fn plus(self, b: Lane) -> Lane {
        let mut out = self.0;
        for l in 0..LANES {
            out[l] += b.0[l];
        }
        Lane(out)
    }
}

/// `sum v^2` in eight partial sums, one a lane: a vector loop, not one chain of dependent adds.
pub fn sum_of_squares(values: &[f64]) -> f64 {
    let chunks = values.chunks_exact(LANES);
    let tail: f64 = chunks.remainder().iter().map(|v| v * v).sum();
    let mut lanes = [0.0; LANES];
    for chunk in chunks {
        for l in 0..LANES {
            lanes[l] += chunk[l] * chunk[l];
        }
    }
    lanes.iter().sum::<f64>() + tail
}

/// Hints the processor to bring the cache line of `slice[index]` into the first-level cache, for
/// streams that cross more page boundaries than the hardware prefetchers follow; nothing when
/// `index` is past the end. A hint: it never faults and changes no result.
#[inline(always)]
pub fn prefetch<T>(slice: &[T], index: usize) {
    #[cfg(target_arch = "x86_64")]
    if index < slice.len() {
        use std::arch::x86_64::{_MM_HINT_T0, _mm_prefetch};
        // SAFETY: the address lies inside `slice`; a prefetch reads nothing architecturally.
        unsafe { _mm_prefetch::<_MM_HINT_T0>(slice.as_ptr().add(index).cast()) };
    }
}

/// `a * b + c`, fused where the kernel is compiled with FMA (never a slow software fma).
#[inline(always)]
pub fn madd<const FMA: bool>(a: f64, b: f64, c: f64) -> f64 {
    if FMA { a.mul_add(b, c) } else { a * b + c }
}

/// Defines `$name` as a dispatcher over the kernel `$kernel::<FMA>` (same arguments).
#[macro_export]
macro_rules! multiversion {
    ($(#[$meta:meta])* $vis:vis fn $name:ident($($arg:ident : $ty:ty),* $(,)?) => $kernel:ident) => {
        $(#[$meta])* $vis fn $name($($arg: $ty),*) {
            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx512f,avx512vl,avx2,fma")]
                unsafe fn avx512($($arg: $ty),*) { $kernel::<true>($($arg),*) }
                #[target_feature(enable = "avx2,fma")]
                unsafe fn avx2($($arg: $ty),*) { $kernel::<true>($($arg),*) }
                if std::arch::is_x86_feature_detected!("avx512f") {
                    // SAFETY: the processor supports AVX-512F, checked just above.
                    return unsafe { avx512($($arg),*) };
                }
                if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
                    // SAFETY: the processor supports AVX2 and FMA, checked just above.
                    return unsafe { avx2($($arg),*) };
                }
            }
            $kernel::<false>($($arg),*)
        }
    };
}

pub use crate::multiversion;

#[cfg(test)]
mod tests {
    use super::*;

    /// The lane sums equal the plain sum to rounding, for lengths with and without a tail.
    #[test]
    fn sum_of_squares_is_the_sum_of_squares() {
        for len in [0, 1, 7, 8, 9, 63, 1000] {
            let values: Vec<f64> = (0..len).map(|i| ((i * 37 % 11) as f64 - 5.0) * 0.25).collect();
            let plain: f64 = values.iter().map(|v| v * v).sum();
            let lanes = sum_of_squares(&values);
            assert!(
                (lanes - plain).abs() <= 1e-14 * plain.max(1.0),
                "{len}: {lanes} vs {plain}"
            );
        }
        assert_eq!(sum_of_squares(&[3.0, 4.0]), 25.0);
    }
}
