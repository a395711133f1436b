//! The loop's telescope pupil: a cell-centred grid spanning the diameter (hcipy's
//! `make_pupil_grid(n, D)`), the circular aperture on it, and the complex field `a exp(i phi)`
//! that every sensor and the science camera receive.

use lantern_model::Grid;
use lantern_model::aperture::{circular_aperture, supersampled_circular_aperture};
use lantern_model::sincos::sin_cos_slice;
use num_complex::Complex64 as C64;
use serde::{Deserialize, Serialize};

use crate::error::{Result, parameter_error, require_positive};

/// Telescope diameter, pupil sampling and the sensing wavelength (phases are radians there).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TelescopeSpec {
    pub diameter_m: f64,
    pub pupil_pixels: usize,
    pub wavelength_m: f64,
    /// Sub-pixels per pixel along each axis over which the aperture's transmission is averaged
    /// (1: each pixel's centre decides).
    pub aperture_supersampling: usize,
}

impl Default for TelescopeSpec {
    /// The paper's (its code, aditya-sengupta/photonics `photonics/simulations/optics.py`): D =
    /// 10 m on 60 pixels, the aperture supersampled 6 times, 1.55 um.
    fn default() -> Self {
        Self {
            diameter_m: 10.0,
            pupil_pixels: 60,
            wavelength_m: 1.55e-6,
            aperture_supersampling: 6,
        }
    }
}

/// The sampled pupil.
#[derive(Debug, Clone)]
pub struct Pupil {
    pub spec: TelescopeSpec,
    pub grid: Grid,
    /// Aperture transmission (1 inside the disk, between 0 and 1 on its supersampled edge),
    /// row-major `[y][x]`.
    pub amplitude: Vec<f64>,
    /// Flat indices of the pixels whose centre lies inside the aperture, where the DM's
    /// Zernike modes are defined (hcipy's are zero beyond the rim; a supersampled edge pixel
    /// centred outside transmits some light, unshaped by the DM).
    pub active: Vec<usize>,
}

impl Pupil {
    /// Samples the aperture of `spec`; refused for non-physical values.
    pub fn new(spec: TelescopeSpec) -> Result<Self> {
        let origin = "telescope";
        require_positive(origin, "diameter_m", spec.diameter_m, "a positive length")?;
        require_positive(origin, "wavelength_m", spec.wavelength_m, "a positive length")?;
        if spec.pupil_pixels < 8 {
            return Err(parameter_error(origin, "pupil_pixels", spec.pupil_pixels, "at least 8"));
        }
        if !(1..=64).contains(&spec.aperture_supersampling) {
            return Err(parameter_error(
                origin,
                "aperture_supersampling",
                spec.aperture_supersampling,
                "1 to 64",
            ));
        }
        let grid = Grid::cell_centred(spec.pupil_pixels, spec.diameter_m);
        let amplitude = supersampled_circular_aperture(&grid, spec.diameter_m, spec.aperture_supersampling);
        let inside = circular_aperture(&grid, spec.diameter_m);
        let active = (0..inside.len()).filter(|&i| inside[i] > 0.0).collect();
        Ok(Self {
            spec,
            grid,
            amplitude,
            active,
        })
    }

    /// Pixels across the pupil.
    pub fn pixels(&self) -> usize {
        self.spec.pupil_pixels
    }

    /// `field = a exp(i phase)`, the phase in radians on the whole grid (vectorised sine and
    /// cosine, about 1 ulp, through stack buffers: no allocation on the loop's hot path).
    pub fn field_into(&self, phase: &[f64], field: &mut [C64]) {
        const CHUNK: usize = 256;
        assert_eq!(phase.len(), self.amplitude.len(), "pupil phase");
        assert_eq!(field.len(), self.amplitude.len(), "pupil field");
        let (mut cos, mut sin) = ([0.0; CHUNK], [0.0; CHUNK]);
        for ((phase, amplitude), field) in phase
            .chunks(CHUNK)
            .zip(self.amplitude.chunks(CHUNK))
            .zip(field.chunks_mut(CHUNK))
        {
            let len = phase.len();
            sin_cos_slice(phase, &mut cos[..len], &mut sin[..len]);
            for (((f, &a), c), s) in field.iter_mut().zip(amplitude).zip(&cos).zip(&sin) {
                *f = if a > 0.0 {
                    C64::new(a * c, a * s)
                } else {
                    C64::default()
                };
            }
        }
    }
}
