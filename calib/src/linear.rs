//! The linear reconstructor (the paper's section 3.1): an interaction matrix by push-pull about
//! flat, `IM[:, m] = (y(+a e_m) - y(-a e_m)) / (2a)`, inverted to a command matrix
//! `CM = V S^+ U^T` from its SVD (`IM = U S V^T`) with a relative singular-value cutoff or a
//! Tikhonov term (`S^+ = S / (S^2 + lambda^2)`); `c = CM (y - y_flat)`.
//!
//! Flux-matched ([`PortFlux::Matched`]), the push-pull is of the model scaled to its flat flux
//! `F` (`lantern_model::port_flux`) and each frame is scaled to `F` before `CM` applies: the
//! reconstruction reads the ports' shape, the same for any total flux.

use lantern_model::dense::regularised_pseudo_inverse;
use lantern_model::port_flux::scale_to_flux;
use lantern_model::{LanternModel, ModelError, PortFlux, Reconstructor, Result};

pub use lantern_model::dense::Regularisation;

/// A calibrated linear reconstructor.
#[derive(Debug, Clone)]
pub struct LinearReconstructor {
    n_ports: usize,
    n_modes: usize,
    /// Intensities of the flat wavefront.
    pub reference: Vec<f64>,
    /// `[N x M]`, per radian.
    pub interaction: Vec<f64>,
    /// `[M x N]`.
    pub command: Vec<f64>,
    /// Singular values of the interaction matrix, descending.
    pub singular_values: Vec<f64>,
    /// The flat model's total flux, to which each frame is scaled when flux-matched.
    matched_flux: Option<f64>,
}

impl LinearReconstructor {
    /// Calibrates on `model` by push-pull of amplitude `amplitude_rad`, on the absolute intensities.
    pub fn calibrate(model: &LanternModel, amplitude_rad: f64, regularisation: Regularisation) -> Result<Self> {
        Self::calibrate_reading(model, amplitude_rad, regularisation, PortFlux::Absolute)
    }

    /// Calibrates on `model` by push-pull of amplitude `amplitude_rad`, reading the ports as `flux`
    /// says (module doc).
    pub fn calibrate_reading(
        model: &LanternModel,
        amplitude_rad: f64,
        regularisation: Regularisation,
        flux: PortFlux,
    ) -> Result<Self> {
        if !(amplitude_rad.is_finite() && amplitude_rad > 0.0) {
            return Err(ModelError::Parameter {
                name: "push-pull amplitude",
                value: amplitude_rad,
                expected: "> 0 rad".into(),
            });
        }
        let (n, m) = (model.n_ports(), model.n_modes());
        let reference = model.intensities(&vec![0.0; m]);
        let matched_flux = flux.is_matched().then(|| reference.iter().sum::<f64>());
        if let Some(f) = matched_flux
            && !(f.is_finite() && f > 0.0)
        {
            return Err(ModelError::Parameter {
                name: "flat flux",
                value: f,
                expected: "> 0 to compare the ports at a common total flux".into(),
            });
        }
        let read = |c: &[f64]| {
            let mut y = model.intensities(c);
            if let Some(f) = matched_flux {
                scale_to_flux(&mut y, f);
            }
            y
        };
        let mut interaction = vec![0.0; n * m];
        for k in 0..m {
            let mut c = vec![0.0; m];
            c[k] = amplitude_rad;
            let plus = read(&c);
            c[k] = -amplitude_rad;
            let minus = read(&c);
            for i in 0..n {
                interaction[i * m + k] = (plus[i] - minus[i]) / (2.0 * amplitude_rad);
            }
        }
        let inverse = regularised_pseudo_inverse(&interaction, n, m, regularisation)?;
        Ok(Self {
            n_ports: n,
            n_modes: m,
            reference,
            interaction,
            command: inverse.matrix,
            singular_values: inverse.singular_values,
            matched_flux,
        })
    }
}

impl Reconstructor for LinearReconstructor {
    fn name(&self) -> &str {
        "linear"
    }

    fn n_ports(&self) -> usize {
        self.n_ports
    }

    fn n_modes(&self) -> usize {
        self.n_modes
    }

    fn reconstruct_checked(&self, intensities: &[f64]) -> Vec<f64> {
        let mut scaled;
        let intensities = match self.matched_flux {
            Some(flux) => {
                scaled = intensities.to_vec();
                scale_to_flux(&mut scaled, flux);
                &scaled[..]
            }
            None => intensities,
        };
        self.command
            .chunks_exact(self.n_ports)
            .map(|row| {
                row.iter()
                    .zip(intensities.iter().zip(&self.reference))
                    .map(|(c, (y, r))| c * (y - r))
                    .sum()
            })
            .collect()
    }
}
