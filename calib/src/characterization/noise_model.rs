//! The noise the fit assumes, with the meanings of the simulated bench's
//! ([`crate::simulation::BenchNoise`]): `photons` a frame into the focal plane (Poisson counts
//! `P y`, variance `mu / P` of the intensity `y = counts / P` whose mean is `mu`) and Gaussian read
//! noise of a fraction of the mean intensity. The maximum-likelihood fit weights each intensity by
//! the inverse of its variance at the model's `mu`,
//! `w_j = 1 / (max(mu_j, 1 / P) / P + (read_noise * mean y)^2)`,
//! the counts' variance floored at one photon so that a dark port keeps a finite weight. With read
//! noise alone every weight is the same and the fit is the plain least squares.

use crate::error::Result;
use crate::simulation::require_noise;

/// The noise the fit weights by.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct NoiseModel {
    /// Photons a frame into the focal plane (Poisson), if any.
    pub photons: Option<f64>,
    /// Gaussian read noise, a fraction of the mean intensity.
    pub read_noise: f64,
}

impl NoiseModel {
    /// Checks the parameters: photons finite and > 0, read noise finite and >= 0.
    pub fn validated(self) -> Result<Self> {
        require_noise(self.read_noise, self.photons)?;
        Ok(self)
    }

    /// Whether the weights depend on the model (photon noise), so that the fit reweights.
    pub fn is_heteroscedastic(&self) -> bool {
        self.photons.is_some()
    }

    /// Weights `1 / var` of intensities whose model means are `mu`, with `mean_intensity` the mean
    /// measured intensity (the read noise's scale). Without photons every weight is 1.
    pub fn weights(&self, mu: &[f64], mean_intensity: f64) -> Vec<f64> {
        let Some(photons) = self.photons else {
            return vec![1.0; mu.len()];
        };
        let read = (self.read_noise * mean_intensity).powi(2);
        mu.iter()
            .map(|&m| 1.0 / (m.max(1.0 / photons) / photons + read))
            .collect()
    }
}
