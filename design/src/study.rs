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
use crate::tolerance::ToleranceCase;

/// Everything an evaluation needs.
#[derive(Debug, Clone)]
pub struct DesignStudy {
    pub space: DesignSpace,
    pub merit: MeritSettings,
    pub weights: ObjectiveWeights,
    pub pupil_pixels: usize,
    /// Throughput of the reference design at the search level (the objective's floor).
    pub reference_throughput: f64,
    /// The reference design's throughput in each of `cases` (the robust objective compares each
    /// built lantern with the reference built the same way); empty: `reference_throughput`.
    pub case_reference_throughputs: Vec<f64>,
    /// The built lanterns the objective averages over (the config's `[tolerance]`): the
    /// nominal design alone, or with joint draws of its errors for a robust search.
    pub cases: Vec<ToleranceCase>,
    pub tolerances: crate::tolerance::ToleranceBox,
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
            case_reference_throughputs: Vec::new(),
            cases: config.tolerance.robust_cases(),
            tolerances: config.tolerance,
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

    /// The figures of the design at `u` in each of the study's cases (the nominal first), its
    /// beam-propagated ports taken from and kept in `cache_dir` when given.
    pub fn case_figures(
        &self,
        u: &[f64],
        fidelity: &Fidelity,
        cache_dir: Option<&std::path::Path>,
        on_step: &(dyn Fn() + Sync),
    ) -> Vec<Result<FiguresOfMerit>> {
        let design = self.space.design(u);
        self.cases
            .iter()
            .map(|case| {
                let built = case.apply(&design, &self.tolerances);
                self.figures(&built, fidelity, cache_dir, on_step)
            })
            .collect()
    }

    /// Scores the reference design (the space's base) in each case at `fidelity` and takes its
    /// throughputs as the objective's floors (the nominal one as `reference_throughput`); its
    /// evaluation, or an error naming the case that could not be built.
    pub fn calibrate_floors(
        &mut self,
        fidelity: &Fidelity,
        cache_dir: Option<&std::path::Path>,
        origin: &str,
    ) -> Result<Evaluation> {
        let u0 = self.space.base_coordinates();
        let start = Instant::now();
        let cases = self.case_figures(&u0, fidelity, cache_dir, &|| {});
        let mut throughputs = Vec::with_capacity(cases.len());
        for (case, figures) in self.cases.iter().zip(&cases) {
            match figures {
                Ok(f) => throughputs.push(f.throughput),
                Err(e) => {
                    return Err(DesignError::config(
                        origin,
                        format!("the base design cannot be evaluated ({}): {e}", case.name),
                    ));
                }
            }
        }
        self.reference_throughput = throughputs[0];
        self.case_reference_throughputs = throughputs;
        Ok(self.evaluation(&u0, &cases, start.elapsed().as_secs_f64()))
    }

    /// The objective of a design from its cases' figures: the mean over the cases, each against
    /// the throughput floor of the reference built with the same errors; infeasible when any case
    /// could not be built or scored.
    pub fn objective(&self, cases: &[Result<FiguresOfMerit>]) -> f64 {
        let floor = |k: usize| {
            self.case_reference_throughputs
                .get(k)
                .copied()
                .unwrap_or(self.reference_throughput)
        };
        let values: Option<Vec<f64>> = cases
            .iter()
            .enumerate()
            .map(|(k, f)| f.as_ref().ok().map(|f| self.weights.value(f, floor(k))))
            .collect();
        match values {
            Some(v) if !v.is_empty() => v.iter().sum::<f64>() / v.len() as f64,
            _ => INFEASIBLE,
        }
    }

    /// The logged evaluation of the design at `u` from its cases' figures (the nominal figures
    /// logged, the status the first failure's reason).
    pub fn evaluation(&self, u: &[f64], cases: &[Result<FiguresOfMerit>], seconds: f64) -> Evaluation {
        let status = match cases.iter().find_map(|f| f.as_ref().err()) {
            None => "ok".to_string(),
            Some(e) => e.to_string(),
        };
        Evaluation {
            index: 0,
            u: u.to_vec(),
            values: self.space.values(u),
            figures: cases.first().and_then(|f| f.as_ref().ok()).copied(),
            objective: self.objective(cases),
            seconds,
            status,
        }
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
        let cases = self.case_figures(u, fidelity, cache_dir, on_step);
        self.evaluation(u, &cases, start.elapsed().as_secs_f64())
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
