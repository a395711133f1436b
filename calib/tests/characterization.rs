//! Characterization solvers against known propagation matrices (synthetic problems).

use lantern_calib::characterization::row_aligned_error;
use lantern_calib::characterization::synthetic::SyntheticProblem;
use lantern_calib::{CalibError, Method, ProbeSet, SolveOptions, characterize};
use proptest::prelude::*;

fn error_of(problem: &SyntheticProblem, method: Method, refine: bool) -> f64 {
    let probes = ProbeSet::new("test", problem.n, problem.fields.clone(), problem.intensities.clone()).unwrap();
    let fit = characterize("test", &probes, SolveOptions { method, refine }).unwrap();
    row_aligned_error(&fit.propagation, &problem.truth, problem.n)
}

#[test]
fn every_solver_is_exact_without_noise() {
    let n = 7;
    let problem = SyntheticProblem::draw(n, n * n, 0.0, 3);
    for method in Method::ALL {
        let refined = error_of(&problem, method, true);
        assert!(refined <= 1e-9, "{}: {refined:e}", method.name());
    }
    // Without refinement: the paper's and the lifted least squares are exact; the cone's
    // Tikhonov term and interior-point tolerance leave a small bias.
    assert!(error_of(&problem, Method::Cone, false) <= 1e-2);
    for n in [7, 19] {
        let problem = SyntheticProblem::draw(n, n * n, 0.0, 4);
        for method in [Method::Paper, Method::Lifted] {
            let error = error_of(&problem, method, false);
            assert!(error <= 1e-9, "{} unrefined, N = {n}: {error:e}", method.name());
        }
    }
}

/// The targets, as the mean over three draws (the ML error itself varies by about 5 %).
#[test]
fn default_meets_the_noise_targets_on_19_ports() {
    let n = 19;
    for (noise, probes, target) in [(1e-3, n * n, 1e-3), (1e-2, n + 2 * n * (n - 1), 2e-3)] {
        let mean = (0..3)
            .map(|seed| error_of(&SyntheticProblem::draw(n, probes, noise, seed), Method::Lifted, true))
            .sum::<f64>()
            / 3.0;
        assert!(mean <= target, "noise {noise}, Q = {probes}: {mean:e}");
    }
}

#[test]
fn uncertainty_matches_the_error() {
    let n = 6;
    let problem = SyntheticProblem::draw(n, 4 * n * n, 1e-2, 5);
    let probes = ProbeSet::new("test", n, problem.fields.clone(), problem.intensities.clone()).unwrap();
    let fit = characterize("test", &probes, SolveOptions::default()).unwrap();
    let predicted = fit.sigma.iter().map(|s| s * s).sum::<f64>().sqrt()
        / problem.truth.iter().map(|z| z.norm_sqr()).sum::<f64>().sqrt();
    let error = row_aligned_error(&fit.propagation, &problem.truth, n);
    assert!(
        error < 3.0 * predicted && error > predicted / 3.0,
        "{error:e} vs {predicted:e}"
    );
}

#[test]
fn too_few_probes_and_missing_basis_probes_are_refused() {
    let n = 4;
    let problem = SyntheticProblem::draw(n, n * n - 1, 0.0, 1);
    let refused = ProbeSet::new("probes.npy", n, problem.fields.clone(), problem.intensities.clone());
    assert!(matches!(refused, Err(CalibError::TooFewProbes { needed: 16, .. })));
    let problem = SyntheticProblem::draw(n, 2 * n * n, 0.0, 1);
    let probes = ProbeSet::new(
        "probes.npy",
        n,
        problem.fields[n * n..].to_vec(),
        problem.intensities[n * n..].to_vec(),
    )
    .unwrap();
    let paper = characterize(
        "probes.npy",
        &probes,
        SolveOptions {
            method: Method::Paper,
            refine: true,
        },
    );
    assert!(
        matches!(paper, Err(CalibError::MissingBasisProbe { element: 0, .. })),
        "{paper:?}"
    );
    assert!(error_of_probes(&probes, &problem) <= 1e-9);
}

fn error_of_probes(probes: &ProbeSet, problem: &SyntheticProblem) -> f64 {
    let fit = characterize("test", probes, SolveOptions::default()).unwrap();
    row_aligned_error(&fit.propagation, &problem.truth, problem.n)
}

#[test]
fn rank_deficient_probes_are_refused() {
    let n = 3;
    // Every probe the same field: the lifted design has rank one.
    let fields = vec![lantern_calib::lantern_model::C64::new(1.0, 0.5); n * n * n];
    let probes = ProbeSet::new("probes.npy", n, fields, vec![1.0; n * n * n]).unwrap();
    let lifted = characterize("probes.npy", &probes, SolveOptions::default());
    assert!(matches!(lifted, Err(CalibError::RankDeficient { .. })), "{lifted:?}");
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(12))]
    #[test]
    fn noise_free_recovery_for_any_size(n in 3usize..19, seed in 0u64..1000) {
        let problem = SyntheticProblem::draw(n, n * n + n, 0.0, seed);
        let error = error_of(&problem, Method::Lifted, true);
        prop_assert!(error <= 1e-9, "n = {n}: {error:e}");
        let error = error_of(&problem, Method::Paper, false);
        prop_assert!(error <= 1e-9, "paper, n = {n}: {error:e}");
    }
}
