//! Minimisers over the unit box `[0, 1]^k` from argmin: Nelder-Mead, particle swarm, and L-BFGS
//! on forward finite-difference gradients (for smooth objectives). Outside the box the objective
//! is taken at the nearest point of the box plus a quadratic wall, so the unbounded methods are
//! pushed back in. Every random draw comes from `seed`.

use argmin::core::{CostFunction, Error as ArgminError, Executor, Gradient, State};
use argmin::solver::linesearch::MoreThuenteLineSearch;
use argmin::solver::neldermead::NelderMead;
use argmin::solver::particleswarm::ParticleSwarm;
use argmin::solver::quasinewton::LBFGS;
use rand_xoshiro::rand_core::SeedableRng;
use serde::{Deserialize, Serialize};

use crate::error::{DesignError, Result};

/// Which minimiser.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Method {
    /// Nelder-Mead from the start, the initial simplex `step` along each axis.
    NelderMead,
    /// Particle swarm of `particles` drawn in the box.
    ParticleSwarm,
    /// L-BFGS (memory 5, More-Thuente line search) on forward differences of `fd_step`.
    Lbfgs,
}

/// A search: the method, its settings, its iteration budget and its seed (`[search]`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SearchSettings {
    pub method: Method,
    pub iterations: u64,
    pub seed: u64,
    /// Nelder-Mead's initial simplex, a fraction of each parameter's range.
    pub step: f64,
    /// L-BFGS's forward-difference step, a fraction of each range (large enough to step over
    /// the objective's numerical noise).
    pub fd_step: f64,
    /// Particles of the swarm.
    pub particles: usize,
}

impl Default for SearchSettings {
    fn default() -> Self {
        Self {
            method: Method::NelderMead,
            iterations: 40,
            seed: 1,
            step: 0.15,
            fd_step: 0.01,
            particles: 12,
        }
    }
}

impl SearchSettings {
    /// About how many evaluations the search makes over `k` parameters (for progress bars):
    /// Nelder-Mead's simplex and about two a step, the swarm's particles each iteration,
    /// L-BFGS's differences and a few line-search points a step.
    pub fn expected_evaluations(&self, k: usize) -> u64 {
        let k = k as u64;
        match self.method {
            Method::NelderMead => k + 1 + 2 * self.iterations,
            Method::ParticleSwarm => self.particles as u64 * (self.iterations + 1),
            Method::Lbfgs => (k + 3) * self.iterations,
        }
    }
}

/// Strength of the wall outside the box.
const WALL: f64 = 1e3;

/// The objective as argmin sees it.
struct BoxProblem<'a> {
    objective: &'a (dyn Fn(&[f64]) -> f64 + Sync),
    fd_step: f64,
}

impl BoxProblem<'_> {
    fn value(&self, u: &[f64]) -> f64 {
        let inside: Vec<f64> = u.iter().map(|v| v.clamp(0.0, 1.0)).collect();
        let outside: f64 = u.iter().zip(&inside).map(|(a, b)| (a - b).powi(2)).sum();
        (self.objective)(&inside) + WALL * outside
    }
}

impl CostFunction for BoxProblem<'_> {
    type Param = Vec<f64>;
    type Output = f64;

    fn cost(&self, u: &Self::Param) -> std::result::Result<f64, ArgminError> {
        Ok(self.value(u))
    }
}

impl Gradient for BoxProblem<'_> {
    type Param = Vec<f64>;
    type Gradient = Vec<f64>;

    /// Forward differences, stepping inwards at the upper face so the step stays in the box.
    fn gradient(&self, u: &Self::Param) -> std::result::Result<Vec<f64>, ArgminError> {
        let f0 = self.value(u);
        Ok((0..u.len())
            .map(|i| {
                let h = if u[i] + self.fd_step > 1.0 {
                    -self.fd_step
                } else {
                    self.fd_step
                };
                let mut v = u.clone();
                v[i] += h;
                (self.value(&v) - f0) / h
            })
            .collect())
    }
}

/// The best point found and its objective.
#[derive(Debug, Clone, PartialEq)]
pub struct SearchResult {
    pub best: Vec<f64>,
    pub best_value: f64,
    pub iterations: u64,
}

fn optimiser_error(e: ArgminError) -> DesignError {
    DesignError::Optimiser(e.to_string())
}

/// Minimises `objective` over `[0, 1]^k` from `start`. The particle swarm draws its particles
/// in the box; the start is evaluated too and returned if no particle beats it.
pub fn minimise(
    objective: &(dyn Fn(&[f64]) -> f64 + Sync),
    start: &[f64],
    settings: &SearchSettings,
) -> Result<SearchResult> {
    let k = start.len();
    if k == 0 {
        return Err(DesignError::Optimiser("no free parameters to search".into()));
    }
    if start.iter().any(|v| !(0.0..=1.0).contains(v)) {
        return Err(DesignError::Optimiser(format!(
            "start {start:?} lies outside the unit box"
        )));
    }
    let problem = |fd_step| BoxProblem { objective, fd_step };
    match settings.method {
        Method::NelderMead => {
            let step = check_step(settings.step)?;
            let mut simplex = vec![start.to_vec()];
            for i in 0..k {
                let mut v = start.to_vec();
                v[i] += if v[i] + step > 1.0 { -step } else { step };
                simplex.push(v);
            }
            let solver = NelderMead::new(simplex)
                .with_sd_tolerance(1e-6)
                .map_err(optimiser_error)?;
            let res = Executor::new(problem(0.0), solver)
                .configure(|s| s.max_iters(settings.iterations))
                .run()
                .map_err(optimiser_error)?;
            let state = res.state();
            Ok(SearchResult {
                best: state.get_best_param().cloned().unwrap_or_else(|| start.to_vec()),
                best_value: state.get_best_cost(),
                iterations: state.get_iter(),
            })
        }
        Method::Lbfgs => {
            let step = check_step(settings.fd_step)?;
            let solver = LBFGS::new(MoreThuenteLineSearch::new(), 5)
                .with_tolerance_grad(1e-8)
                .map_err(optimiser_error)?;
            let res = Executor::new(problem(step), solver)
                .configure(|s| s.param(start.to_vec()).max_iters(settings.iterations))
                .run()
                .map_err(optimiser_error)?;
            let state = res.state();
            let best = state.get_best_param().cloned().unwrap_or_else(|| start.to_vec());
            Ok(SearchResult {
                best: best.iter().map(|v| v.clamp(0.0, 1.0)).collect(),
                best_value: state.get_best_cost(),
                iterations: state.get_iter(),
            })
        }
        Method::ParticleSwarm => {
            let particles = settings.particles;
            if particles < 2 {
                return Err(DesignError::Parameter {
                    name: "particles".into(),
                    value: particles as f64,
                    expected: "at least 2".into(),
                });
            }
            let solver = ParticleSwarm::new((vec![0.0; k], vec![1.0; k]), particles)
                .with_rng_generator(rand_xoshiro::Xoshiro256PlusPlus::seed_from_u64(settings.seed));
            let res = Executor::new(problem(0.0), solver)
                .configure(|s| s.max_iters(settings.iterations))
                .run()
                .map_err(optimiser_error)?;
            let state = res.state();
            let best = state
                .get_best_param()
                .map(|p| p.position.clone())
                .ok_or_else(|| DesignError::Optimiser("the swarm found no point".into()))?;
            // The swarm's own draw ignores the start; report it if nothing beat it.
            let at_start = problem(0.0).value(start);
            let (best, best_value) = if at_start < state.get_best_cost() {
                (start.to_vec(), at_start)
            } else {
                (best, state.get_best_cost())
            };
            Ok(SearchResult {
                best,
                best_value,
                iterations: state.get_iter(),
            })
        }
    }
}

fn check_step(step: f64) -> Result<f64> {
    if step.is_finite() && step > 0.0 && step < 1.0 {
        Ok(step)
    } else {
        Err(DesignError::Parameter {
            name: "search step".into(),
            value: step,
            expected: "in (0, 1), a fraction of each parameter's range".into(),
        })
    }
}
