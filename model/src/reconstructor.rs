//! The one interface every wavefront reconstructor implements: port intensities `[N]` (fractions
//! of the power entering the focal plane) to modal coefficients `[M]` (radians), one frame or a
//! batch. The CLI, the closed loop and the design optimiser take any of them.

use rayon::prelude::*;

use crate::error::{ModelError, Result};

/// Port intensities to modal coefficients.
pub trait Reconstructor: Send + Sync {
    /// Short name (`linear`, `gradient`, ...).
    fn name(&self) -> &str;
    /// Number of ports `N` it reads.
    fn n_ports(&self) -> usize;
    /// Number of modes `M` it returns.
    fn n_modes(&self) -> usize;
    /// Coefficients of one frame, whose intensities are already checked.
    fn reconstruct_checked(&self, intensities: &[f64]) -> Vec<f64>;

    /// Coefficients of one frame. Slightly negative intensities (bench data after background
    /// subtraction) are valid; a wrong length or a non-finite value is refused.
    fn reconstruct(&self, intensities: &[f64]) -> Result<Vec<f64>> {
        check_intensities(intensities, self.n_ports(), 0)?;
        Ok(self.reconstruct_checked(intensities))
    }

    /// Coefficients `[S x M]` of frames `[S x N]`, in parallel.
    fn reconstruct_batch(&self, intensities: &[f64]) -> Result<Vec<f64>> {
        self.check_batch(intensities)?;
        Ok(intensities
            .par_chunks_exact(self.n_ports())
            .flat_map_iter(|frame| self.reconstruct_checked(frame))
            .collect())
    }

    /// Checks frames `[S x N]`: a whole number of frames, finite values.
    fn check_batch(&self, intensities: &[f64]) -> Result<()> {
        let n = self.n_ports();
        if intensities.len() % n != 0 {
            return Err(ModelError::Shape {
                origin: self.name().into(),
                array: "intensities".into(),
                found: vec![intensities.len()],
                expected: format!("[S, {n}]"),
            });
        }
        for (s, frame) in intensities.chunks_exact(n).enumerate() {
            check_intensities(frame, n, s)?;
        }
        Ok(())
    }
}

/// Checks one frame: length `n`, finite values.
pub fn check_intensities(frame: &[f64], n: usize, sample: usize) -> Result<()> {
    if frame.len() != n {
        return Err(ModelError::Shape {
            origin: "reconstructor".into(),
            array: "intensities".into(),
            found: vec![frame.len()],
            expected: format!("[{n}] (the model's ports)"),
        });
    }
    match frame.iter().position(|v| !v.is_finite()) {
        None => Ok(()),
        Some(i) => Err(ModelError::NonFinite {
            origin: "reconstructor".into(),
            array: "intensities".into(),
            index: sample * n + i,
        }),
    }
}
