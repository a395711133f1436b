//! The fitting basis of characterization (the paper's section 3.4): the push-pull interaction
//! matrix over the `N - 1` modes Noll 2..N (the model's first `N - 1` modes), its SVD
//! `IM = U S V^T`, the phase screens of the `N - 1` right singular vectors (at a chosen RMS) and
//! the flat wavefront. Their focal fields, as coordinates `g_k = B u_k` in the model's input
//! basis, are the columns of `G` `[N x N]`, which must have rank `N`.
//!
//! A focal field `u` has fitting-basis coordinates `f = G^{-1} B u` (its least-squares projection
//! on the basis, exact since the basis spans the lantern's input space). These coordinates do not
//! change if `B` is replaced by `M B` for any invertible `M`: any model of the optics with the
//! right input space (an ideal lantern, a previous fit) gives the same plan.

use faer::Mat;
use faer::linalg::solvers::Solve;
use lantern_model::{C64, LanternModel, ModelError};

use crate::error::{CalibError, Result};
use crate::linear::{LinearReconstructor, Regularisation};

/// Push-pull amplitude of the interaction matrix, radians.
pub const PUSH_PULL_RAD: f64 = 0.01;

/// The basis screens and their focal fields.
#[derive(Debug, Clone)]
pub struct FittingBasis {
    n: usize,
    n_modes: usize,
    /// Modal commands of the `N` basis probes `[N x M]`: flat, then `rms V[:, k]`.
    pub commands: Vec<f64>,
    /// Singular values of the interaction matrix, descending.
    pub singular_values: Vec<f64>,
    /// Condition number of `G`.
    pub condition_number: f64,
    /// `G^{-1}` `[N x N]`.
    inverse: Mat<C64>,
}

impl FittingBasis {
    /// The basis of `model` with screens of `screen_rms_rad` RMS. `origin` names the model.
    pub fn new(origin: &str, model: &LanternModel, screen_rms_rad: f64) -> Result<Self> {
        lantern_model::error::require_positive("screen RMS (rad)", screen_rms_rad)?;
        let (n, m) = (model.n_ports(), model.n_modes());
        let zernikes = n - 1;
        if m < zernikes || n < 2 {
            return Err(CalibError::TooFewModes {
                origin: origin.into(),
                modes: m,
                ports: n,
                needed: zernikes.max(1),
            });
        }
        let sensed = model.with_first_modes(zernikes)?;
        let linear = LinearReconstructor::calibrate(&sensed, PUSH_PULL_RAD, Regularisation::Cutoff { fraction: 0.0 })?;
        let im = Mat::<f64>::from_fn(n, zernikes, |i, k| linear.interaction[i * zernikes + k]);
        let svd = im
            .thin_svd()
            .map_err(|e| CalibError::Solver(format!("SVD of the interaction matrix: {e:?}")))?;
        let v = svd.V();
        let mut commands = vec![0.0; n * m];
        for k in 1..n {
            for z in 0..zernikes {
                commands[k * m + z] = screen_rms_rad * v[(z, k - 1)];
            }
        }
        let fields: Vec<Vec<C64>> = commands.chunks_exact(m).map(|c| model.basis_coordinates(c)).collect();
        let g = Mat::<C64>::from_fn(n, n, |i, k| fields[k][i]);
        let s = g
            .singular_values()
            .map_err(|e| CalibError::Solver(format!("singular values of the fitting basis: {e:?}")))?;
        let (largest, smallest) = (
            s.iter().copied().fold(0.0, f64::max),
            s.iter().copied().fold(f64::INFINITY, f64::min),
        );
        if smallest.is_nan() || smallest <= 1e-10 * largest {
            return Err(CalibError::RankDeficient {
                origin: origin.into(),
                what: format!("the fitting basis (its {n} focal fields)"),
                ratio: smallest / largest,
            });
        }
        let inverse = g.partial_piv_lu().solve(Mat::<C64>::identity(n, n));
        Ok(Self {
            n,
            n_modes: m,
            commands,
            singular_values: linear.singular_values,
            condition_number: largest / smallest,
            inverse,
        })
    }

    /// Number of basis elements (and ports) `N`.
    pub fn len(&self) -> usize {
        self.n
    }

    /// Never empty once built.
    pub fn is_empty(&self) -> bool {
        self.n == 0
    }

    /// Number of modal commands `M`.
    pub fn n_modes(&self) -> usize {
        self.n_modes
    }

    /// The propagation matrix of a known lantern in this basis, `A G` `[N x N]`: column `k` is
    /// the lantern's port amplitudes of basis probe `k` (what characterization recovers).
    pub fn propagation_of(&self, lantern: &LanternModel) -> Vec<C64> {
        let mut ws = lantern.workspace();
        let columns: Vec<Vec<C64>> = self
            .commands
            .chunks_exact(self.n_modes)
            .map(|c| lantern.port_amplitudes_with(c, &mut ws).to_vec())
            .collect();
        (0..self.n * self.n).map(|i| columns[i % self.n][i / self.n]).collect()
    }

    /// The coordinates model: `model`'s optics with the pupil-to-fitting-basis operator
    /// `G^{-1} B` `[N x P*P]` as its ports, so that its port amplitudes are a pupil field's
    /// coordinates and a fitted `A` after it is the fitted lantern (`to_ports = A G^-1 B`).
    pub fn coordinates(&self, model: &LanternModel) -> Result<LanternModel> {
        let pixels = model.pupil_pixels() * model.pupil_pixels();
        if model.n_ports() != self.n || model.n_modes() != self.n_modes {
            return Err(ModelError::Shape {
                origin: "fitting basis".into(),
                array: "to_ports".into(),
                found: vec![model.n_ports(), pixels],
                expected: format!("[{}, P*P] and {} modes", self.n, self.n_modes),
            }
            .into());
        }
        let b = model.to_basis();
        let projector = (0..self.n)
            .flat_map(|i| (0..pixels).map(move |p| (0..self.n).map(|k| self.inverse[(i, k)] * b[k * pixels + p]).sum()))
            .collect();
        Ok(LanternModel::from_ports(
            model.pupil_pixels(),
            model.pupil_amplitude().to_vec(),
            model.modes().to_vec(),
            projector,
            model.wavelength_m(),
        )?)
    }
}
