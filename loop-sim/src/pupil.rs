//! The loop's telescope pupil: a cell-centred grid spanning the diameter (hcipy's
//! `make_pupil_grid(n, D)`), the circular aperture on it, and the complex field `a exp(i phi)`
//! that every sensor and the science camera receive.

use lantern_model::Grid;
use lantern_model::aperture::circular_aperture;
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
}

impl Default for TelescopeSpec {
    /// The paper's: D = 10 m on 120 pixels, 1.55 um.
    fn default() -> Self {
        Self {
            diameter_m: 10.0,
            pupil_pixels: 120,
            wavelength_m: 1.55e-6,
        }
    }
}

/// The sampled pupil.
#[derive(Debug, Clone)]
pub struct Pupil {
    pub spec: TelescopeSpec,
    pub grid: Grid,
    /// Aperture transmission, 1 inside the disk, row-major `[y][x]`.
    pub amplitude: Vec<f64>,
    /// Flat indices of the pixels inside the aperture.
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
        let grid = Grid::cell_centred(spec.pupil_pixels, spec.diameter_m);
        let amplitude = circular_aperture(&grid, spec.diameter_m);
        let active = (0..amplitude.len()).filter(|&i| amplitude[i] > 0.0).collect();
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
