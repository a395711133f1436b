//! Transposes of blocks of 8-byte elements (`f64`, single-precision complex), the data movement
//! between the two passes of separable solvers: the BPM's x and y sweeps, the pyramid's 2-D FFTs.
//!
//! The block is walked in panels of [`PANEL_COLUMNS`] source columns, each panel eight source rows
//! at a time: eight lines of a power-of-two stride still fit the cache's associativity, every
//! destination line is written whole, and a panel's destination rows (one page each for a
//! 512-wide `f64` plane) stay few enough for the TLB. With AVX2 each 4 x 4 tile is four loads,
//! eight shuffles and four stores.

use num_complex::Complex32;

/// Source columns (destination rows) of one panel.
const PANEL_COLUMNS: usize = 8;

/// An element of exactly eight bytes, moved as its bits.
///
/// # Safety
/// Implementors are plain data of size and alignment at most 8 with no padding, so that their
/// bits may be copied as an `f64`'s.
pub unsafe trait Word64: Copy {}

// SAFETY: eight bytes of plain data each.
unsafe impl Word64 for f64 {}
// SAFETY: eight bytes of plain data each.
unsafe impl Word64 for u64 {}
// SAFETY: `#[repr(C)]` pair of `f32`, eight bytes, no padding.
unsafe impl Word64 for Complex32 {}

/// `dst[c * dst_stride + r] = src[r * src_stride + c]` for `r < rows`, `c < cols`.
///
/// Panics if either slice is too short for its block.
pub fn transpose_block<T: Word64>(
    src: &[T],
    src_stride: usize,
    dst: &mut [T],
    dst_stride: usize,
    rows: usize,
    cols: usize,
) {
    const { assert!(std::mem::size_of::<T>() == 8) };
    if rows == 0 || cols == 0 {
        return;
    }
    assert!(cols <= src_stride && rows <= dst_stride, "transpose strides");
    assert!(src.len() >= (rows - 1) * src_stride + cols, "transpose source");
    assert!(dst.len() >= (cols - 1) * dst_stride + rows, "transpose destination");
    #[cfg(target_arch = "x86_64")]
    if crate::simd::simd_level() >= crate::simd::SimdLevel::Avx2 {
        // SAFETY: AVX2 is present (`simd_level` never exceeds the processor's) and both blocks lie inside their slices
        // (asserted above); `T` is eight bytes of plain data (`Word64`).
        unsafe {
            avx2::transpose(
                src.as_ptr().cast(),
                src_stride,
                dst.as_mut_ptr().cast(),
                dst_stride,
                rows,
                cols,
            )
        };
        return;
    }
    transpose_scalar(src, src_stride, dst, dst_stride, rows, cols);
}

/// The element-by-element transpose of the block, in the same panels.
fn transpose_scalar<T: Copy>(src: &[T], src_stride: usize, dst: &mut [T], dst_stride: usize, rows: usize, cols: usize) {
    for c0 in (0..cols).step_by(PANEL_COLUMNS) {
        let c1 = (c0 + PANEL_COLUMNS).min(cols);
        for r0 in (0..rows).step_by(8) {
            let r1 = (r0 + 8).min(rows);
            for c in c0..c1 {
                for r in r0..r1 {
                    dst[c * dst_stride + r] = src[r * src_stride + c];
                }
            }
        }
    }
}

#[cfg(target_arch = "x86_64")]
mod avx2 {
    use std::arch::x86_64::*;

    /// Four rows of the source block, transposed into four rows of the destination.
    ///
    /// # Safety
    /// AVX2; `src` readable for rows `0..4` (stride `ss`) and columns `0..4`, `dst` writable for
    /// rows `0..4` (stride `ds`) and columns `0..4`.
    #[target_feature(enable = "avx2")]
    unsafe fn tile(src: *const f64, ss: usize, dst: *mut f64, ds: usize) {
        // SAFETY: the caller's bounds.
        unsafe {
            let a0 = _mm256_loadu_pd(src);
            let a1 = _mm256_loadu_pd(src.add(ss));
            let a2 = _mm256_loadu_pd(src.add(2 * ss));
            let a3 = _mm256_loadu_pd(src.add(3 * ss));
            // [a00 a10 a02 a12], [a01 a11 a03 a13], [a20 a30 a22 a32], [a21 a31 a23 a33].
            let t0 = _mm256_unpacklo_pd(a0, a1);
            let t1 = _mm256_unpackhi_pd(a0, a1);
            let t2 = _mm256_unpacklo_pd(a2, a3);
            let t3 = _mm256_unpackhi_pd(a2, a3);
            _mm256_storeu_pd(dst, _mm256_permute2f128_pd(t0, t2, 0x20));
            _mm256_storeu_pd(dst.add(ds), _mm256_permute2f128_pd(t1, t3, 0x20));
            _mm256_storeu_pd(dst.add(2 * ds), _mm256_permute2f128_pd(t0, t2, 0x31));
            _mm256_storeu_pd(dst.add(3 * ds), _mm256_permute2f128_pd(t1, t3, 0x31));
        }
    }

    /// The whole block: 4 x 4 tiles eight source rows at a time, the ragged edges element by
    /// element.
    ///
    /// # Safety
    /// AVX2; the block lies inside both buffers (see [`super::transpose_block`]).
    #[target_feature(enable = "avx2")]
    pub unsafe fn transpose(src: *const f64, ss: usize, dst: *mut f64, ds: usize, rows: usize, cols: usize) {
        let (rows4, cols4) = (rows / 4 * 4, cols / 4 * 4);
        // SAFETY: every tile and element below is inside the block.
        unsafe {
            for c0 in (0..cols4).step_by(super::PANEL_COLUMNS) {
                let c1 = (c0 + super::PANEL_COLUMNS).min(cols4);
                for r0 in (0..rows4).step_by(8) {
                    let pair = if r0 + 8 <= rows4 { 2 } else { 1 };
                    for c in (c0..c1).step_by(4) {
                        for half in 0..pair {
                            let r = r0 + 4 * half;
                            tile(src.add(r * ss + c), ss, dst.add(c * ds + r), ds);
                        }
                    }
                }
            }
            for r in 0..rows {
                let first_col = if r < rows4 { cols4 } else { 0 };
                for c in first_col..cols {
                    *dst.add(c * ds + r) = *src.add(r * ss + c);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn reference(src: &[u64], ss: usize, rows: usize, cols: usize, ds: usize) -> Vec<u64> {
        let mut dst = vec![u64::MAX; (cols.max(1) - 1) * ds + rows];
        for r in 0..rows {
            for c in 0..cols {
                dst[c * ds + r] = src[r * ss + c];
            }
        }
        dst
    }

    /// Every shape from 0 to 13 on each side, inside wider strides, against the definition; the
    /// destination's padding is left alone.
    #[test]
    fn blocks_of_every_small_shape_match_the_definition() {
        for rows in 0..14 {
            for cols in 0..14 {
                let (ss, ds) = (cols + 3, rows + 5);
                let src: Vec<u64> = (0..rows.max(1) * ss).map(|i| i as u64 * 7 + 1).collect();
                let expected = reference(&src, ss, rows, cols, ds);
                let mut dst = vec![u64::MAX; expected.len()];
                transpose_block(&src, ss, &mut dst, ds, rows, cols);
                assert_eq!(dst, expected, "{rows} x {cols}");
                let mut scalar = vec![u64::MAX; expected.len()];
                transpose_scalar(&src, ss, &mut scalar, ds, rows, cols);
                assert_eq!(scalar, expected, "scalar {rows} x {cols}");
            }
        }
    }

    #[test]
    fn complex_elements_keep_their_parts() {
        let m = 9;
        let src: Vec<Complex32> = (0..m * m)
            .map(|i| Complex32::new(i as f32, -(i as f32) - 0.5))
            .collect();
        let mut dst = vec![Complex32::default(); m * m];
        transpose_block(&src, m, &mut dst, m, m, m);
        for r in 0..m {
            for c in 0..m {
                assert_eq!(dst[c * m + r], src[r * m + c]);
            }
        }
    }
}
