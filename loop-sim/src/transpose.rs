//! Cache-blocked transposes of square row-major arrays, for the 2-D FFTs of the pyramid.

use num_complex::Complex32 as C32;

const BLOCK: usize = 16;

/// Row `r` of `dst` (length `m`) is column `columns[r]` of the `m x m` array `src`. With
/// `columns = 0..m` this is the full transpose.
pub fn gather_columns<T: Copy>(src: &[T], m: usize, columns: &[usize], dst: &mut [T]) {
    gather(src, m, columns, dst, |v, _| v);
}

lantern_model::multiversion! {
    /// As [`gather_columns`], element `i` of every gathered row multiplied by `scale[i]`.
    pub fn gather_columns_scaled(src: &[C32], m: usize, columns: &[usize], scale: &[C32], dst: &mut [C32]) => gather_scaled_kernel
}

#[inline(always)]
fn gather_scaled_kernel<const FMA: bool>(src: &[C32], m: usize, columns: &[usize], scale: &[C32], dst: &mut [C32]) {
    assert_eq!(scale.len(), m, "transpose scale");
    gather(src, m, columns, dst, |v, i| v * scale[i]);
}

#[inline(always)]
fn gather<T: Copy>(src: &[T], m: usize, columns: &[usize], dst: &mut [T], map: impl Fn(T, usize) -> T) {
    assert_eq!(src.len(), m * m, "transpose source");
    assert_eq!(dst.len(), columns.len() * m, "transpose destination");
    for r0 in (0..columns.len()).step_by(BLOCK) {
        let r1 = (r0 + BLOCK).min(columns.len());
        for i0 in (0..m).step_by(BLOCK) {
            let i1 = (i0 + BLOCK).min(m);
            for (r, &c) in columns[r0..r1].iter().enumerate() {
                let row = &mut dst[(r0 + r) * m..(r0 + r + 1) * m];
                for i in i0..i1 {
                    row[i] = map(src[i * m + c], i);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn full_and_partial_transposes() {
        let m = 37;
        let src: Vec<usize> = (0..m * m).collect();
        let all: Vec<usize> = (0..m).collect();
        let mut dst = vec![0; m * m];
        gather_columns(&src, m, &all, &mut dst);
        for i in 0..m {
            for j in 0..m {
                assert_eq!(dst[i * m + j], src[j * m + i]);
            }
        }
        let some = [3, 20, 36];
        let mut part = vec![0; 3 * m];
        gather_columns(&src, m, &some, &mut part);
        for (r, &c) in some.iter().enumerate() {
            for i in 0..m {
                assert_eq!(part[r * m + i], src[i * m + c]);
            }
        }
    }
}
