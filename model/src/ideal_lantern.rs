//! The ideal lantern: a stand-in for a beam-propagated basis. Its input basis is the first `N`
//! guided LP modes of the multimode entrance (the lantern's cladding as core, the low-index
//! jacket as cladding), orthonormalised on the focal window, and its propagation matrix is a
//! seeded Haar-random unitary standing for the adiabatic taper's mode mixing.

use faer::Mat;
use num_complex::Complex64 as C64;
use rand::SeedableRng;
use rand::rngs::StdRng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

use crate::error::{ModelError, Result, require_positive};
use crate::fibre_modes::{LpMode, StepIndexFibre};
use crate::grid::Grid;
use crate::input_basis::InputBasis;

/// Parameters of the ideal lantern's multimode entrance and of its focal window.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct IdealLanternSpec {
    /// Radius of the multimode region (the lantern's cladding) at the entrance.
    pub entrance_radius_um: f64,
    /// Index of the multimode region (the lantern's cladding).
    pub entrance_index: f64,
    /// Index around it (the jacket).
    pub jacket_index: f64,
    /// Number of single-mode ports `N`.
    pub ports: usize,
    /// Pixels along each side of the focal window.
    pub window_pixels: usize,
    /// Pitch of the focal window.
    pub window_pitch_um: f64,
}

impl Default for IdealLanternSpec {
    /// The paper's 19-port lantern: 18.5 um entrance radius, cladding 1.4504, jacket of NA 0.125
    /// against it (V = 9.37 at 1.55 um), on a 96 x 96 um window at the BPM's 1 um pitch.
    fn default() -> Self {
        let entrance_index: f64 = 1.4504;
        Self {
            entrance_radius_um: 18.5,
            entrance_index,
            jacket_index: (entrance_index * entrance_index - 0.125f64 * 0.125).sqrt(),
            ports: 19,
            window_pixels: 96,
            window_pitch_um: 1.0,
        }
    }
}

/// A built ideal lantern.
#[derive(Debug, Clone)]
pub struct IdealLantern {
    /// Orthonormal LP-mode fields on the focal window.
    pub basis: InputBasis,
    /// Propagation matrix `A` (`N x N`, rows are ports), a Haar-random unitary.
    pub propagation: Vec<C64>,
    /// The LP modes kept (highest effective index first) and those dropped.
    pub kept: Vec<LpMode>,
    pub dropped: Vec<LpMode>,
    /// The entrance as a fibre at the build wavelength.
    pub entrance: StepIndexFibre,
}

impl IdealLanternSpec {
    /// The entrance fibre at `wavelength_um`.
    pub fn entrance(&self, wavelength_um: f64) -> StepIndexFibre {
        StepIndexFibre {
            core_radius_um: self.entrance_radius_um,
            core_index: self.entrance_index,
            cladding_index: self.jacket_index,
            wavelength_um,
        }
    }

    /// The cell-centred focal window.
    pub fn window(&self) -> Grid {
        Grid::cell_centred(self.window_pixels, self.window_pixels as f64 * self.window_pitch_um)
    }

    /// Builds the lantern at `wavelength_um` with the unitary drawn from `seed`.
    pub fn build(&self, wavelength_um: f64, seed: u64) -> Result<IdealLantern> {
        require_positive("window_pitch_um", self.window_pitch_um)?;
        if self.ports == 0 || self.window_pixels < 2 {
            return Err(ModelError::Parameter {
                name: "ports",
                value: self.ports as f64,
                expected: "at least one port on a window of at least 2 pixels".into(),
            });
        }
        let entrance = self.entrance(wavelength_um);
        let modes = entrance.guided_modes()?;
        if modes.len() < self.ports {
            return Err(ModelError::Physics(format!(
                "the entrance (V = {:.3}) guides {} LP modes, fewer than the {} ports",
                entrance.v_number(),
                modes.len(),
                self.ports
            )));
        }
        let (kept, dropped) = modes.split_at(self.ports);
        let grid = self.window();
        let mut fields = Vec::with_capacity(self.ports * grid.len());
        for mode in kept {
            fields.extend(
                entrance
                    .sample(mode, &grid, 0.0, 0.0)
                    .into_iter()
                    .map(|v| C64::new(v, 0.0)),
            );
        }
        let labels = kept.iter().map(LpMode::label).collect();
        let basis = InputBasis::new(grid, fields, labels)?.orthonormalised()?;
        Ok(IdealLantern {
            basis,
            propagation: haar_unitary(self.ports, seed),
            kept: kept.to_vec(),
            dropped: dropped.to_vec(),
            entrance,
        })
    }
}

/// A Haar-distributed `n x n` unitary (row-major) from `seed`: the QR factor of a complex
/// Gaussian matrix with the phases of `R`'s diagonal moved into `Q` (Mezzadri 2007).
pub fn haar_unitary(n: usize, seed: u64) -> Vec<C64> {
    let mut rng = StdRng::seed_from_u64(seed);
    let mut draw = || -> f64 { StandardNormal.sample(&mut rng) };
    let mut entries = Vec::with_capacity(n * n);
    for _ in 0..n * n {
        entries.push(C64::new(draw(), draw()) * std::f64::consts::FRAC_1_SQRT_2);
    }
    let z = Mat::<C64>::from_fn(n, n, |i, j| entries[i * n + j]);
    let qr = z.qr();
    let q = qr.compute_Q();
    let r = qr.R();
    let mut out = vec![C64::default(); n * n];
    for i in 0..n {
        for j in 0..n {
            let d = r[(j, j)];
            let phase = if d.norm() > 0.0 {
                d / d.norm()
            } else {
                C64::new(1.0, 0.0)
            };
            out[i * n + j] = q[(i, j)] * phase;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn haar_unitary_is_unitary_and_seeded() {
        let n = 19;
        let a = haar_unitary(n, 7);
        for i in 0..n {
            for j in 0..n {
                let dot: C64 = (0..n).map(|k| a[k * n + i].conj() * a[k * n + j]).sum();
                let want = if i == j { 1.0 } else { 0.0 };
                assert!((dot - want).norm() < 1e-12);
            }
        }
        assert_eq!(a, haar_unitary(n, 7));
        assert_ne!(a, haar_unitary(n, 8));
    }

    #[test]
    fn paper_entrance_keeps_19_of_23_modes() {
        let lantern = IdealLanternSpec::default().build(1.55, 1).unwrap();
        assert_eq!(lantern.kept.len(), 19);
        assert_eq!(lantern.dropped.len(), 4);
        let min_kept = lantern
            .kept
            .iter()
            .map(|m| m.effective_index)
            .fold(f64::INFINITY, f64::min);
        assert!(lantern.dropped.iter().all(|m| m.effective_index < min_kept));
        let g = lantern.basis.gram();
        for i in 0..19 {
            for j in 0..19 {
                let want = if i == j { 1.0 } else { 0.0 };
                assert!((g[i * 19 + j] - want).norm() < 1e-12);
            }
        }
    }
}
