//! The lantern behind its injection optics, uncollapsed: pupil field -> Fraunhofer propagation to
//! the lantern entrance -> overlaps with the input basis -> propagation matrix -> ports. This is
//! the physical chain the collapsed [`LanternModel`] is made from, and what it is checked against.

use num_complex::Complex64 as C64;
use rayon::prelude::*;

use crate::error::{ModelError, Result};
use crate::fraunhofer::Fraunhofer;
use crate::injection::Injection;
use crate::input_basis::InputBasis;
use crate::lantern_model::LanternModel;
use crate::propagation;
use crate::zernike::ZernikeBasis;

/// Injection optics, sensed modes, input basis and propagation matrix.
#[derive(Debug, Clone)]
pub struct LanternOptics {
    pub injection: Injection,
    pub pupil_amplitude: Vec<f64>,
    pub modes: ZernikeBasis,
    pub propagator: Fraunhofer,
    pub basis: InputBasis,
    /// `A`, `N x N` row-major.
    pub propagation: Vec<C64>,
    /// `1 / sqrt(sum a^2 w_p)`: normalises the flat pupil to unit power.
    power_normalisation: f64,
}

impl LanternOptics {
    /// Assembles the chain; the sensed modes are sampled on the injection's pupil grid.
    pub fn new(injection: Injection, nolls: &[usize], basis: InputBasis, propagation: Vec<C64>) -> Result<Self> {
        let injection = injection.validated()?;
        let n = basis.len();
        if propagation.len() != n * n {
            return Err(ModelError::Shape {
                origin: "lantern optics".into(),
                array: "propagation".into(),
                found: vec![propagation.len()],
                expected: format!("[{n}, {n}]"),
            });
        }
        let pupil = injection.pupil_grid();
        let pupil_amplitude = injection.pupil_amplitude();
        let power: f64 = pupil_amplitude.iter().map(|a| a * a).sum::<f64>() * pupil.weight();
        Ok(Self {
            modes: ZernikeBasis::new(&pupil, injection.pupil_diameter_m, nolls)?,
            propagator: injection.propagator(&basis.grid)?,
            injection,
            pupil_amplitude,
            basis,
            propagation,
            power_normalisation: 1.0 / power.sqrt(),
        })
    }

    /// Pupil field for modal coefficients, normalised to unit power.
    pub fn pupil_field(&self, coefficients: &[f64]) -> Vec<C64> {
        let pixels = self.pupil_amplitude.len();
        (0..pixels)
            .map(|p| {
                let phase: f64 = coefficients
                    .iter()
                    .enumerate()
                    .map(|(m, c)| c * self.modes.mode(m)[p])
                    .sum();
                C64::from_polar(self.pupil_amplitude[p] * self.power_normalisation, phase)
            })
            .collect()
    }

    /// Focal field at the lantern entrance.
    pub fn focal_field(&self, coefficients: &[f64]) -> Vec<C64> {
        self.propagator.forward(&self.pupil_field(coefficients))
    }

    /// Port intensities through the whole chain.
    pub fn intensities(&self, coefficients: &[f64]) -> Vec<f64> {
        let f = self.basis.project(&self.focal_field(coefficients));
        propagation::intensities(&self.propagation, &f)
    }

    /// The collapsed model: row `k` of the basis projection is
    /// `s w_p conj(F^dagger b_k)`, since `<b_k, F u>_focal = <F^dagger b_k, u>_pupil`.
    pub fn collapse(&self) -> Result<LanternModel> {
        let w_p = self.injection.pupil_grid().weight();
        let s = self.power_normalisation;
        let rows: Vec<Vec<C64>> = (0..self.basis.len())
            .into_par_iter()
            .map(|k| {
                self.propagator
                    .adjoint(self.basis.field(k))
                    .into_iter()
                    .map(|z| z.conj() * (s * w_p))
                    .collect()
            })
            .collect();
        LanternModel::new(
            self.injection.pupil_pixels,
            self.pupil_amplitude.clone(),
            self.modes.values.clone(),
            rows.concat(),
            self.propagation.clone(),
            Some(self.injection.wavelength_m),
        )
    }
}
