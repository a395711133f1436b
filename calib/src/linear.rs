//! The linear reconstructor (the paper's section 3.1): an interaction matrix by push-pull about
//! flat, `IM[:, m] = (y(+a e_m) - y(-a e_m)) / (2a)`, inverted to a command matrix
//! `CM = V S^+ U^T` from its SVD (`IM = U S V^T`) with a relative singular-value cutoff or a
//! Tikhonov term (`S^+ = S / (S^2 + lambda^2)`); `c = CM (y - y_flat)`.

use faer::Mat;
use lantern_model::{LanternModel, ModelError, Reconstructor, Result};

/// How the interaction matrix is inverted.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Regularisation {
    /// Drop singular values below `fraction` of the largest.
    Cutoff { fraction: f64 },
    /// `s / (s^2 + lambda^2)`.
    Tikhonov { lambda: f64 },
}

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
        let im = Mat::<f64>::from_fn(n, m, |i, k| interaction[i * m + k]);
        let svd = im
            .thin_svd()
            .map_err(|e| ModelError::Physics(format!("SVD of the interaction matrix failed: {e:?}")))?;
        let (u, v) = (svd.U(), svd.V());
        let s: Vec<f64> = (0..n.min(m)).map(|i| svd.S()[i]).collect();
        let largest = s.iter().copied().fold(0.0, f64::max);
        let inverse: Vec<f64> = s
            .iter()
            .map(|&x| match regularisation {
                Regularisation::Cutoff { fraction } => {
                    if x > fraction * largest {
                        1.0 / x
                    } else {
                        0.0
                    }
                }
                Regularisation::Tikhonov { lambda } => x / (x * x + lambda * lambda),
            })
            .collect();
        let mut command = vec![0.0; m * n];
        for a in 0..m {
            for i in 0..n {
                command[a * n + i] = (0..s.len()).map(|r| v[(a, r)] * inverse[r] * u[(i, r)]).sum();
            }
        }
        let mut singular_values = s;
        singular_values.sort_by(|a, b| b.total_cmp(a));
        Ok(Self {
            n_ports: n,
            n_modes: m,
            reference,
            interaction,
            command,
            singular_values,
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
