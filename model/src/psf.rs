//! Point-spread functions and the Strehl ratio.

use num_complex::Complex64 as C64;

/// Intensity `|E|^2` of a field.
pub fn intensity(field: &[C64]) -> Vec<f64> {
    field.iter().map(|z| z.norm_sqr()).collect()
}

/// Strehl ratio as hcipy's `get_strehl_from_focal`: the image's value at the peak pixel of the
/// unaberrated reference image, divided by that peak. Both images must carry the same total
/// power (the same pupil amplitude).
pub fn strehl_from_focal(image: &[f64], reference: &[f64]) -> f64 {
    assert_eq!(image.len(), reference.len(), "image and reference sizes");
    let (peak_index, peak) =
        reference.iter().copied().enumerate().fold(
            (0, f64::NEG_INFINITY),
            |best, (i, v)| if v > best.1 { (i, v) } else { best },
        );
    image[peak_index] / peak
}
