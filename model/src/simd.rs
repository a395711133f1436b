//! Runtime selection of the instruction set for hot kernels, and the 8-lane vector they use.
//!
//! A kernel is written once, as plain Rust over [`Lane`]s and scalars, generic over whether fused
//! multiply-add is available; [`multiversion!`] compiles it for AVX-512, for AVX2 + FMA and for
//! the baseline, and calls the widest one the processor has ([`simd_level`]), or a narrower one
//! where the environment variable `LANTERN_SIMD` (`avx2` or `baseline`) asks: an AVX-512 machine
//! then times the path of an AVX2-only one in this crate's kernels and transposes. The libraries
//! the project calls (faer's products and solves, rustfft's transforms) choose their own
//! instruction sets and do not follow it.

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

/// The instruction sets a kernel is compiled for, narrowest first.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum SimdLevel {
    /// The target's baseline (SSE2 on x86_64), no fused multiply-add.
    Baseline,
    /// AVX2 and FMA.
    Avx2,
    /// AVX-512 (F and VL), AVX2 and FMA.
    Avx512,
}

impl SimdLevel {
    /// The name `LANTERN_SIMD` takes and reports print.
    pub fn name(self) -> &'static str {
        match self {
            Self::Baseline => "baseline",
            Self::Avx2 => "avx2",
            Self::Avx512 => "avx512",
        }
    }

    /// The widest level this processor runs.
    pub fn detected() -> Self {
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx512f")
                && std::arch::is_x86_feature_detected!("avx512vl")
                && std::arch::is_x86_feature_detected!("avx2")
                && std::arch::is_x86_feature_detected!("fma")
            {
                return Self::Avx512;
            }
            if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
                return Self::Avx2;
            }
        }
        Self::Baseline
    }

    /// The level `LANTERN_SIMD` asks for (unset: none), or an error naming the values it takes.
    pub fn requested() -> Result<Option<Self>, String> {
        match std::env::var("LANTERN_SIMD") {
            Err(std::env::VarError::NotPresent) => Ok(None),
            Ok(v) if v == "avx512" => Ok(Some(Self::Avx512)),
            Ok(v) if v == "avx2" => Ok(Some(Self::Avx2)),
            Ok(v) if v == "baseline" => Ok(Some(Self::Baseline)),
            Ok(v) => Err(format!("LANTERN_SIMD = `{v}`: expected avx512, avx2 or baseline")),
            Err(_) => Err("LANTERN_SIMD is not valid Unicode: expected avx512, avx2 or baseline".into()),
        }
    }
}

/// The level the kernels run at: the processor's widest, narrowed to `LANTERN_SIMD` where it is
/// set (never widened beyond what the processor runs; an invalid value is ignored here, and
/// refused by the command line program before any kernel runs). Read once.
pub fn simd_level() -> SimdLevel {
    static LEVEL: std::sync::OnceLock<SimdLevel> = std::sync::OnceLock::new();
    *LEVEL.get_or_init(|| {
        let cpu = SimdLevel::detected();
        match SimdLevel::requested() {
            Ok(Some(asked)) => asked.min(cpu),
            _ => cpu,
        }
    })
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
                match $crate::simd::simd_level() {
                    // SAFETY: `simd_level` never exceeds what the processor supports
                    // (`SimdLevel::detected`).
                    $crate::simd::SimdLevel::Avx512 => return unsafe { avx512($($arg),*) },
                    // SAFETY: as above.
                    $crate::simd::SimdLevel::Avx2 => return unsafe { avx2($($arg),*) },
                    $crate::simd::SimdLevel::Baseline => {}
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
