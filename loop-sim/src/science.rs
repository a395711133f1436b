//! The science image: the PSF at the lantern's entrance and its Strehl ratio.
//!
//! hcipy's `get_strehl_from_focal` divides the image at the peak pixel of the unaberrated PSF by
//! that peak. On a focal grid that holds the optical axis (hcipy's `make_focal_grid`) the peak
//! pixel is the axis, where the Fraunhofer field is the pupil sum times a constant, so the Strehl
//! is `|sum E|^2 / |sum a|^2` exactly: one pass over the pupil instead of a focal image.

use num_complex::Complex64 as C64;

/// Strehl ratio of a pupil field whose unaberrated amplitude is `amplitude`.
pub fn strehl_on_axis(field: &[C64], amplitude: &[f64]) -> f64 {
    let sum: C64 = field.iter().sum();
    let reference: f64 = amplitude.iter().sum();
    sum.norm_sqr() / (reference * reference)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pupil::{Pupil, TelescopeSpec};
    use lantern_model::Grid;
    use lantern_model::fraunhofer::Fraunhofer;
    use lantern_model::psf::{intensity, strehl_from_focal};
    use lantern_model::zernike::zernike;

    #[test]
    fn equals_the_focal_plane_definition() {
        let pupil = Pupil::new(TelescopeSpec {
            pupil_pixels: 48,
            ..TelescopeSpec::default()
        })
        .unwrap();
        let (d, wavelength) = (pupil.spec.diameter_m, pupil.spec.wavelength_m);
        let focal_length_m = 6.5 * d;
        let lambda_f_um = wavelength * focal_length_m / d * 1e6;
        let focal = Grid::focal(4.0, 8.0, lambda_f_um);
        let propagator = Fraunhofer::new(&pupil.grid, &focal, wavelength, focal_length_m).unwrap();
        let flat: Vec<C64> = pupil.amplitude.iter().map(|&a| C64::new(a, 0.0)).collect();
        let phase: Vec<f64> = (0..pupil.amplitude.len())
            .map(|i| {
                let (x, y) = (pupil.grid.x(i % 48), pupil.grid.y(i / 48));
                0.4 * zernike(4, d, x, y) - 0.3 * zernike(7, d, x, y) + 0.2 * zernike(3, d, x, y)
            })
            .collect();
        let mut field = vec![C64::default(); flat.len()];
        pupil.field_into(&phase, &mut field);
        let want = strehl_from_focal(
            &intensity(&propagator.forward(&field)),
            &intensity(&propagator.forward(&flat)),
        );
        let got = strehl_on_axis(&field, &pupil.amplitude);
        assert!((got - want).abs() < 1e-12, "{got} vs {want}");
        // Marechal: exp(-sigma^2) for sigma^2 = 0.29 rad^2, to second order.
        assert!((got - (-0.29f64).exp()).abs() < 0.03, "{got}");
    }
}
