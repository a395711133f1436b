//! The linear reconstructor (the paper's section 3.1): an interaction matrix by push-pull about
//! flat, `IM[:, m] = (y(+a e_m) - y(-a e_m)) / (2a)`, inverted to a command matrix
//! `CM = V S^+ U^T` from its SVD (`IM = U S V^T`) with a relative singular-value cutoff or a
//! Tikhonov term (`S^+ = S / (S^2 + lambda^2)`); `c = CM (y - y_flat)`.

use lantern_model::dense::regularised_pseudo_inverse;
use lantern_model::{LanternModel, ModelError, Reconstructor, Result};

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
}

impl LinearReconstructor {
    /// Calibrates on `model` by push-pull of amplitude `amplitude_rad`.
    pub fn calibrate(model: &LanternModel, amplitude_rad: f64, regularisation: Regularisation) -> Result<Self> {
        if !(amplitude_rad.is_finite() && amplitude_rad > 0.0) {
            return Err(ModelError::Parameter {
                name: "push-pull amplitude",
                value: amplitude_rad,
                expected: "> 0 rad".into(),
            });
        }
        let (n, m) = (model.n_ports(), model.n_modes());
        let reference = model.intensities(&vec![0.0; m]);
        let mut interaction = vec![0.0; n * m];
        for k in 0..m {
            let mut c = vec![0.0; m];
            c[k] = amplitude_rad;
            let plus = model.intensities(&c);
            c[k] = -amplitude_rad;
            let minus = model.intensities(&c);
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
