//! How far one lantern model is from another in what a user observes: the port intensities on
//! random aberrations and the Jacobian at flat. Used to converge the beam propagator (a basis
//! against the same construction at a finer step) and to judge a characterization (a fitted model
//! against the bench lantern it was fitted to).
//!
//! Per screen the relative difference is `||I_a - I_b||_2 / ||I_b||_2` over the N ports; the
//! Jacobian's is `||J_a - J_b||_F / ||J_b||_F`. Neither sees a phase per port, which no
//! intensity does.

use rayon::prelude::*;
use serde::Serialize;

use crate::error::{ModelError, Result};
use crate::lantern_model::LanternModel;

/// The differences of a model from a reference model.
#[derive(Debug, Clone, Serialize)]
pub struct ModelComparison {
    pub screens: usize,
    /// Median over the screens of the relative difference of the port intensities.
    pub intensity_median: f64,
    /// Largest relative difference of the port intensities over the screens.
    pub intensity_max: f64,
    /// Relative (Frobenius) difference of the Jacobians at flat.
    pub jacobian_at_flat: f64,
    /// Flat-wavefront throughput of the model and of the reference.
    pub flat_throughput: [f64; 2],
}

/// The relative difference of the port intensities `||a - b|| / ||b||`.
pub fn relative_difference(a: &[f64], b: &[f64]) -> f64 {
    let diff: f64 = a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum();
    let norm: f64 = b.iter().map(|y| y * y).sum();
    (diff / norm).sqrt()
}

/// Median of finite values (NaN for none).
pub fn median(values: &[f64]) -> f64 {
    let mut v: Vec<f64> = values.iter().copied().filter(|x| x.is_finite()).collect();
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    let k = v.len() / 2;
    if v.len() % 2 == 1 {
        v[k]
    } else {
        0.5 * (v[k - 1] + v[k])
    }
}

/// Compares `model` with `reference` on `coefficients` `[S x M]`. The two must sense the same
/// modes on the same pupil (the same `modes` array) with the same number of ports.
pub fn compare_models(model: &LanternModel, reference: &LanternModel, coefficients: &[f64]) -> Result<ModelComparison> {
    let (m, n) = (reference.n_modes(), reference.n_ports());
    if model.n_modes() != m || model.n_ports() != n || model.pupil_pixels() != reference.pupil_pixels() {
        return Err(ModelError::Physics(format!(
            "models differ in shape: {} ports, {} modes, {} pupil pixels against the reference's {n}, {m}, {}",
            model.n_ports(),
            model.n_modes(),
            model.pupil_pixels(),
            reference.pupil_pixels()
        )));
    }
    let same_modes = model
        .modes()
        .iter()
        .zip(reference.modes())
        .all(|(a, b)| (a - b).abs() <= 1e-9 * (1.0 + b.abs()))
        && model.pupil_amplitude() == reference.pupil_amplitude();
    if !same_modes {
        return Err(ModelError::Physics(
            "the models sense different modes or pupils: compare models built with the same pupil and modes".into(),
        ));
    }
    if coefficients.is_empty() || coefficients.len() % m != 0 {
        return Err(ModelError::Shape {
            origin: "model comparison".into(),
            array: "coefficients".into(),
            found: vec![coefficients.len()],
            expected: format!("[S, {m}] with S >= 1"),
        });
    }
    let (ya, yb) = (
        model.intensities_batch(coefficients),
        reference.intensities_batch(coefficients),
    );
    let per_screen: Vec<f64> = ya
        .par_chunks(n)
        .zip(yb.par_chunks(n))
        .map(|(a, b)| relative_difference(a, b))
        .collect();
    let flat = vec![0.0; m];
    let (_, ja) = model.jacobian(&flat);
    let (_, jb) = reference.jacobian(&flat);
    Ok(ModelComparison {
        screens: per_screen.len(),
        intensity_median: median(&per_screen),
        intensity_max: per_screen.iter().copied().fold(0.0, f64::max),
        jacobian_at_flat: relative_difference(&ja, &jb),
        flat_throughput: [model.flat_throughput(), reference.flat_throughput()],
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn relative_difference_and_median() {
        assert!((relative_difference(&[3.0, 4.0], &[0.0, 5.0]) - 10f64.sqrt() / 5.0).abs() < 1e-15);
        assert_eq!(median(&[3.0, 1.0, 2.0]), 2.0);
        assert_eq!(median(&[4.0, 1.0, 2.0, 3.0]), 2.5);
        assert!(median(&[]).is_nan());
    }
}
