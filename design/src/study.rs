//! A design study: designs of a [`DesignSpace`] evaluated at a fidelity level, scored by the
//! objective, logged; and the optimisation that drives it (the physics here, progress and files
//! with the caller).

use std::sync::Mutex;
use std::time::Instant;

use crate::config::DesignConfig;
use crate::design_space::DesignSpace;
use crate::error::{DesignError, Result};
use crate::evaluation_log::{Evaluation, EvaluationLog};
use crate::fidelity::Fidelity;
use crate::figures_of_merit::{FiguresOfMerit, MeritSettings, figures_of_merit};
use crate::lantern_design::LanternDesign;
use crate::objective::{INFEASIBLE, ObjectiveWeights};
use crate::search::{SearchResult, SearchSettings, minimise};

/// Everything an evaluation needs.
#[derive(Debug, Clone)]
pub struct DesignStudy {
    pub space: DesignSpace,
    pub merit: MeritSettings,
    pub weights: ObjectiveWeights,
    pub pupil_pixels: usize,
    /// Throughput of the reference design at the search level (the objective's floor).
    pub reference_throughput: f64,
}

impl DesignStudy {
    /// The study a config describes, with no throughput floor yet (set `reference_throughput`
    /// from the reference design's evaluation at the level the objective is scored on).
    pub fn from_config(config: &DesignConfig, origin: &str) -> Result<Self> {
        Ok(Self {
            space: config.space(origin)?,
            merit: config.merit,
            weights: config.objective,
            pupil_pixels: config.pupil_pixels,
            reference_throughput: 0.0,
        })
    }

    /// The figures of merit of `design` at `fidelity`.
    pub fn figures(
        &self,
        design: &LanternDesign,
        fidelity: &Fidelity,
        cache_dir: Option<&std::path::Path>,
        on_step: &(dyn Fn() + Sync),
    ) -> Result<FiguresOfMerit> {
        design.check_modes()?;
        let model = fidelity.model(
            &design.geometry()?,
            design.injection(self.pupil_pixels)?,
            &design.sensed_nolls,
            cache_dir,
            on_step,
        )?;
        figures_of_merit(&model, &self.merit)
    }

    /// Evaluates the design at `u`, its beam-propagated ports taken from and kept in `cache_dir`
    /// when given: a design that cannot be built is logged with its reason and the infeasible
    /// objective, never an error.
    pub fn evaluate(
        &self,
        u: &[f64],
        fidelity: &Fidelity,
        cache_dir: Option<&std::path::Path>,
        on_step: &(dyn Fn() + Sync),
    ) -> Evaluation {
        let start = Instant::now();
        let design = self.space.design(u);
        let (figures, objective, status) = match self.figures(&design, fidelity, cache_dir, on_step) {
            Ok(f) => (
                Some(f),
                self.weights.value(&f, self.reference_throughput),
                "ok".to_string(),
            ),
            Err(e) => (None, INFEASIBLE, e.to_string()),
        };
        Evaluation {
            index: 0,
            u: u.to_vec(),
            values: self.space.values(u),
            figures,
            objective,
            seconds: start.elapsed().as_secs_f64(),
            status,
        }
    }
}

/// What a search found.
#[derive(Debug, Clone)]
pub struct Optimisation {
    pub result: SearchResult,
    pub best: LanternDesign,
    /// Evaluations, in order (replayed ones included).
    pub evaluations: Vec<Evaluation>,
    /// How many came from the earlier run's log.
    pub replayed: usize,
}

impl Optimisation {
    /// The figures of the best point, as its evaluation logged them.
    pub fn best_figures(&self) -> Option<FiguresOfMerit> {
        self.evaluations
            .iter()
            .find(|e| e.u == self.result.best)
            .and_then(|e| e.figures)
    }
}

/// Minimises the study's objective at the `fidelity` level from normalised coordinates `start`
/// (the base design's for a first search, a winner's for a refinement), logging every evaluation
/// to `log` (and replaying what an earlier run logged); `on_evaluation` sees each.
pub fn optimise(
    study: &DesignStudy,
    fidelity: &Fidelity,
    start: &[f64],
    search: &SearchSettings,
    log: &EvaluationLog,
    on_evaluation: &(dyn Fn(&Evaluation) + Sync),
) -> Result<Optimisation> {
    let failure: Mutex<Option<DesignError>> = Mutex::new(None);
    let replayed = Mutex::new(0usize);
    let objective = |u: &[f64]| -> f64 {
        let e = match log.replayed(u) {
            Some(e) => {
                *replayed.lock().expect("not poisoned") += 1;
                e.clone()
            }
            None => study.evaluate(u, fidelity, None, &|| {}),
        };
        let value = e.objective;
        match log.record(e, true) {
            Ok(e) => on_evaluation(&e),
            Err(err) => {
                failure.lock().expect("not poisoned").get_or_insert(err);
            }
        }
        value
    };
    let result = minimise(&objective, start, search)?;
    if let Some(err) = failure.into_inner().expect("not poisoned") {
        return Err(err);
    }
    Ok(Optimisation {
        best: study.space.design(&result.best),
        result,
        evaluations: log.rows(),
        replayed: replayed.into_inner().expect("not poisoned"),
    })
}
