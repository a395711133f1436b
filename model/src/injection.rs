//! The injection optics: a telescope pupil imaged onto the lantern entrance by a lens of
//! f-number `F` (paper: D = 10 m, f/6.5 at 1.55 um, `lambda F = 10.075 um`).

use serde::{Deserialize, Serialize};

use crate::aperture::circular_aperture;
use crate::error::{ModelError, Result, require_positive};
use crate::fraunhofer::Fraunhofer;
use crate::grid::Grid;

/// Pupil sampling and the beam that feeds the lantern.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Injection {
    pub pupil_diameter_m: f64,
    pub pupil_pixels: usize,
    pub f_number: f64,
    pub wavelength_m: f64,
}

impl Default for Injection {
    /// The paper's injection: D = 10 m on 60 pupil pixels, f/6.5, 1.55 um.
    fn default() -> Self {
        Self {
            pupil_diameter_m: 10.0,
            pupil_pixels: 60,
            f_number: 6.5,
            wavelength_m: 1.55e-6,
        }
    }
}

impl Injection {
    /// Checks that every parameter is physical.
    pub fn validated(self) -> Result<Self> {
        require_positive("pupil_diameter_m", self.pupil_diameter_m)?;
        require_positive("f_number", self.f_number)?;
        require_positive("wavelength_m", self.wavelength_m)?;
        if self.pupil_pixels < 2 {
            return Err(ModelError::Parameter {
                name: "pupil_pixels",
                value: self.pupil_pixels as f64,
                expected: "at least 2".into(),
            });
        }
        Ok(self)
    }

    /// Focal length `F D` in metres.
    pub fn focal_length_m(&self) -> f64 {
        self.f_number * self.pupil_diameter_m
    }

    /// `lambda F`, the focal-plane resolution element, in micrometres.
    pub fn lambda_f_number_um(&self) -> f64 {
        self.wavelength_m * 1e6 * self.f_number
    }

    /// The cell-centred pupil grid (metres) spanning exactly the diameter.
    pub fn pupil_grid(&self) -> Grid {
        Grid::cell_centred(self.pupil_pixels, self.pupil_diameter_m)
    }

    /// The unobstructed circular pupil on [`Self::pupil_grid`].
    pub fn pupil_amplitude(&self) -> Vec<f64> {
        circular_aperture(&self.pupil_grid(), self.pupil_diameter_m)
    }

    /// Propagator from the pupil to a focal grid in micrometres.
    pub fn propagator(&self, focal_um: &Grid) -> Result<Fraunhofer> {
        Fraunhofer::new(&self.pupil_grid(), focal_um, self.wavelength_m, self.focal_length_m())
    }
}
