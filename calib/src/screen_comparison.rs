//! How well one lantern model predicts another on new random screens: the paper's draw over the
//! models' modes (RMS uniform in a range), optionally with higher-order content beyond them (an
//! isotropic random direction over the Zernikes after the models' modes, up to a last Noll index,
//! of a set RMS: what a closed loop leaves beyond the modes a characterization probed). The
//! comparison itself is [`lantern_model::model_comparison::compare_models`].

use lantern_model::LanternModel;
use lantern_model::model_comparison::{ModelComparison, compare_models};

use crate::error::Result;
use crate::paper_draw::{paper_draw_between, stream_seed, with_higher_order};

/// The screens of a comparison.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ScreenSpec {
    pub screens: usize,
    /// RMS over the models' modes, uniform in `[min, max]` rad.
    pub rms_rad: (f64, f64),
    /// RMS of the content beyond the models' modes (0: none).
    pub higher_order_rms_rad: f64,
    /// The last Noll index of that content.
    pub higher_order_last_noll: usize,
    pub seed: u64,
}

impl ScreenSpec {
    /// `screens` screens of the paper's draw with RMS in `rms_rad`, nothing beyond the modes.
    pub fn in_modes(screens: usize, rms_rad: (f64, f64), seed: u64) -> Self {
        Self {
            screens,
            rms_rad,
            higher_order_rms_rad: 0.0,
            higher_order_last_noll: 0,
            seed,
        }
    }

    /// The same screens with `rms_rad` of content over the Noll modes after the models' up to
    /// `last_noll`.
    pub fn with_higher_order(self, rms_rad: f64, last_noll: usize) -> Self {
        Self {
            higher_order_rms_rad: rms_rad,
            higher_order_last_noll: last_noll,
            ..self
        }
    }
}

/// Compares `model` with `reference` on the screens of `spec` (both sensing the same Zernikes
/// Noll 2..M+1 on the same pupil when higher-order content is asked for).
pub fn compare_on_screens(
    model: &LanternModel,
    reference: &LanternModel,
    spec: &ScreenSpec,
) -> Result<ModelComparison> {
    let m = reference.n_modes();
    let (min, max) = spec.rms_rad;
    let draw = paper_draw_between(spec.screens.max(1), m, min, max, spec.seed)?;
    if spec.higher_order_rms_rad == 0.0 {
        return Ok(compare_models(model, reference, &draw)?);
    }
    let last = spec.higher_order_last_noll;
    let (model, reference) = (
        model.with_zernikes_through(last)?,
        reference.with_zernikes_through(last)?,
    );
    let higher = reference.n_modes() - m;
    let screens = with_higher_order(
        &draw,
        m,
        higher,
        spec.higher_order_rms_rad,
        stream_seed(spec.seed, "higher order"),
    )?;
    Ok(compare_models(&model, &reference, &screens)?)
}
