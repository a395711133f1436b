//! The characterization study: error of every solver, with and without refinement, on random
//! problems ([`super::synthetic`]) against read noise (0, 1e-3, 1e-2 of the mean intensity, at
//! `Q = N^2`) and against the number of probes (`N^2`, `2 N^2`, `4 N^2`, at 1e-2).

use std::time::Instant;

use super::synthetic::SyntheticProblem;
use super::{Method, ProbeSet, SolveOptions, characterize, row_aligned_error};
use crate::error::Result;

/// One problem setting.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StudyCase {
    pub read_noise: f64,
    pub probes: usize,
}

/// The settings of the two sweeps, the shared `(1e-2, N^2)` once.
pub fn study_cases(n: usize) -> Vec<StudyCase> {
    let q = n * n;
    [(0.0, q), (1e-3, q), (1e-2, q), (1e-2, 2 * q), (1e-2, 4 * q)]
        .into_iter()
        .map(|(read_noise, probes)| StudyCase { read_noise, probes })
        .collect()
}

/// The result of one solver on one setting over the trials.
#[derive(Debug, Clone)]
pub struct StudyRow {
    pub case: StudyCase,
    pub options: SolveOptions,
    pub median_error: f64,
    pub max_error: f64,
    pub median_seconds: f64,
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Runs every case for `trials` seeded draws of `n` ports; `progress` is called after each solve.
pub fn run_study(n: usize, trials: usize, seed: u64, mut progress: impl FnMut()) -> Result<Vec<StudyRow>> {
    let mut rows = Vec::new();
    for case in study_cases(n) {
        let problems: Vec<SyntheticProblem> = (0..trials.max(1) as u64)
            .map(|t| SyntheticProblem::draw(n, case.probes, case.read_noise, seed.wrapping_mul(1000).wrapping_add(t)))
            .collect();
        for method in Method::ALL {
            for refine in [false, true] {
                let options = SolveOptions {
                    method,
                    refine,
                    ..SolveOptions::default()
                };
                let mut errors = Vec::new();
                let mut seconds = Vec::new();
                for p in &problems {
                    let probes = ProbeSet::new("study", n, n, p.fields.clone(), p.intensities.clone())?;
                    let start = Instant::now();
                    let fit = characterize("study", &probes, options)?;
                    seconds.push(start.elapsed().as_secs_f64());
                    errors.push(row_aligned_error(&fit.propagation, &p.truth, n));
                    progress();
                }
                rows.push(StudyRow {
                    case,
                    options,
                    max_error: errors.iter().copied().fold(0.0, f64::max),
                    median_error: median(errors),
                    median_seconds: median(seconds),
                });
            }
        }
    }
    Ok(rows)
}
