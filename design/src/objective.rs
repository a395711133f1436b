//! The weighted objective the search minimises:
//! `J = w_crb log10(crb_rad) + w_range range_rms_rad + w_condition log10(condition)
//!      - w_throughput throughput + 100 max(0, 1 - throughput / floor)`,
//! where the floor is a fraction of the reference design's throughput (the paper's), so "a lower
//! CRB at equal or higher throughput" is the default search. A weighted figure that is NaN or
//! infinite (a range never computed, a mode unseen at flat) scores [`INFEASIBLE`], the worst.

use serde::{Deserialize, Serialize};

use crate::figures_of_merit::FiguresOfMerit;

/// Weights of the objective, set in the config's `[objective]` table.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ObjectiveWeights {
    pub crb: f64,
    pub range: f64,
    pub condition: f64,
    pub throughput: f64,
    /// Throughput floor as a fraction of the reference design's (0: no floor).
    pub min_throughput_vs_reference: f64,
}

impl Default for ObjectiveWeights {
    fn default() -> Self {
        Self {
            crb: 1.0,
            range: 0.5,
            condition: 0.0,
            throughput: 0.0,
            min_throughput_vs_reference: 1.0,
        }
    }
}

/// Objective value of a design that could not be built (cores outside the cladding, ...).
pub const INFEASIBLE: f64 = 1e3;

impl ObjectiveWeights {
    /// `J` of `figures`, with the throughput floor taken from `reference_throughput`; a figure of
    /// non-zero weight that is not finite gives [`INFEASIBLE`].
    pub fn value(&self, figures: &FiguresOfMerit, reference_throughput: f64) -> f64 {
        let term = |w: f64, v: f64| if w == 0.0 { 0.0 } else { w * v };
        let floor = self.min_throughput_vs_reference * reference_throughput;
        let shortfall = if floor > 0.0 {
            (1.0 - figures.throughput / floor).max(0.0)
        } else {
            0.0
        };
        let j = term(self.crb, figures.crb_rad.log10())
            + term(self.range, figures.range_rms_rad)
            + term(self.condition, figures.condition_number.log10())
            - term(self.throughput, figures.throughput)
            + 100.0 * shortfall;
        if j.is_finite() { j } else { INFEASIBLE }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_weighted_figure_that_is_nan_scores_infeasible() {
        let figures = FiguresOfMerit {
            crb_rad: 1e-2,
            condition_number: 3.0,
            range_rms_rad: f64::NAN,
            throughput: 0.9,
        };
        let weights = ObjectiveWeights::default();
        assert_eq!(weights.value(&figures, 0.9), INFEASIBLE);
        let unweighted = ObjectiveWeights { range: 0.0, ..weights };
        assert!((unweighted.value(&figures, 0.9) + 2.0).abs() < 1e-12);
    }
}
