//! Characterization solvers against known propagation matrices (synthetic problems), square
//! (`N x N`, the paper's) and rectangular (`N x K`), and the coverage of their uncertainties.

use lantern_calib::characterization::row_aligned_error;
use lantern_calib::characterization::synthetic::SyntheticProblem;
use lantern_calib::lantern_model::C64;
use lantern_calib::{CalibError, Method, NoiseModel, ProbeSet, SolveOptions, characterize};
use proptest::prelude::*;
use rand::SeedableRng;
use rand::rngs::StdRng;
use rand_distr::{Distribution, Poisson, StandardNormal};

fn options(method: Method, refine: bool) -> SolveOptions {
    SolveOptions {
        method,
        refine,
        ..SolveOptions::default()
    }
}

fn probes_of(problem: &SyntheticProblem) -> ProbeSet {
    ProbeSet::new(
        "test",
        problem.ports,
        problem.elements,
        problem.fields.clone(),
        problem.intensities.clone(),
    )
    .unwrap()
}

fn error_of(problem: &SyntheticProblem, method: Method, refine: bool) -> f64 {
    let fit = characterize("test", &probes_of(problem), options(method, refine)).unwrap();
    row_aligned_error(&fit.propagation, &problem.truth, problem.elements)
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

/// `N x K` with more elements than ports: each step (the cross terms, the lifted fit, the
/// refinement) is exact on noise-free data.
#[test]
fn rectangular_problems_are_solved_exactly() {
    let (ports, elements) = (5, 9);
    let problem = SyntheticProblem::draw_rectangular(ports, elements, elements * elements + 4, 0.0, None, 6).unwrap();
    for method in Method::ALL {
        let error = error_of(&problem, method, true);
        assert!(error <= 1e-9, "{}: {error:e}", method.name());
    }
    for method in [Method::Paper, Method::Lifted] {
        let error = error_of(&problem, method, false);
        assert!(error <= 1e-9, "{} unrefined: {error:e}", method.name());
    }
}

/// With fewer probes than the `K^2` lifted unknowns, the lifted start fits the leading principal
/// directions of the fields and the refinement the rest: exact on noise-free data whose last
/// elements are weakly excited (as a large fitting basis's are).
#[test]
fn a_large_basis_is_fitted_from_its_leading_directions() {
    let (ports, elements, q) = (4, 12, 80);
    let mut problem = SyntheticProblem::draw_rectangular(ports, elements, q, 0.0, None, 8).unwrap();
    for (j, f) in problem.fields.chunks_exact_mut(elements).enumerate() {
        for (k, z) in f.iter_mut().enumerate().skip(6) {
            *z *= if j < elements { 1.0 } else { 0.03 * (k as f64 - 4.0) };
        }
    }
    problem.intensities = intensities(&problem.truth, &problem.fields, elements);
    assert!(q < elements * elements);
    let error = error_of(&problem, Method::Lifted, true);
    assert!(error <= 1e-8, "{error:e}");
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

/// Noise-free intensities `|A f|^2` `[Q x N]`.
fn intensities(truth: &[C64], fields: &[C64], elements: usize) -> Vec<f64> {
    fields
        .chunks_exact(elements)
        .flat_map(|f| {
            truth
                .chunks_exact(elements)
                .map(|a| a.iter().zip(f).map(|(a, f)| a * f).sum::<C64>().norm_sqr())
                .collect::<Vec<f64>>()
        })
        .collect()
}

/// The row with element 0 real and non-negative, the gauge of `A.npy`.
fn gauged(row: &[C64]) -> Vec<C64> {
    let phase = C64::from_polar(1.0, -row[0].arg());
    row.iter().map(|z| z * phase).collect()
}

/// RMS over trials and elements of (error of A in its gauge) / sigma, and over trials, new fields
/// and ports of (error of the predicted intensity) / (its propagated sigma).
struct Coverage {
    elements: f64,
    intensities: f64,
    mean_square_error: f64,
}

/// Repeated fits of one truth with fresh noise (`noisy` draws it), seeded.
fn coverage(
    problem: &SyntheticProblem,
    noise: NoiseModel,
    trials: u64,
    noisy: impl Fn(&[f64], &mut StdRng) -> Vec<f64>,
) -> Coverage {
    let (n, k) = (problem.ports, problem.elements);
    let truth: Vec<C64> = problem.truth.chunks_exact(k).flat_map(gauged).collect();
    let clean = intensities(&problem.truth, &problem.fields, k);
    let mut rng = StdRng::seed_from_u64(77);
    let new_fields: Vec<C64> = (0..50 * k)
        .map(|i| {
            let re: f64 = StandardNormal.sample(&mut rng);
            let im: f64 = StandardNormal.sample(&mut rng);
            C64::new(re + if i % k == 0 { 2.0 } else { 0.0 }, im) * std::f64::consts::FRAC_1_SQRT_2
        })
        .collect();
    let (mut elements, mut predicted, mut mse) = (Vec::new(), Vec::new(), 0.0);
    for trial in 0..trials {
        let mut rng = StdRng::seed_from_u64(1000 + trial);
        let y = noisy(&clean, &mut rng);
        let probes = ProbeSet::new("coverage", n, k, problem.fields.clone(), y).unwrap();
        let fit = characterize(
            "coverage",
            &probes,
            SolveOptions {
                noise,
                ..SolveOptions::default()
            },
        )
        .unwrap();
        for ((a, t), s) in fit.propagation.iter().zip(&truth).zip(&fit.sigma) {
            elements.push((a - t).norm() / s);
            mse += (a - t).norm_sqr();
        }
        for f in new_fields.chunks_exact(k) {
            let want = intensities(&problem.truth, f, k);
            let got = fit.intensities(f);
            for ((w, g), s) in want.iter().zip(&got).zip(fit.intensity_sigmas(f)) {
                predicted.push((g - w) / s);
            }
        }
    }
    let rms = |v: &[f64]| (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt();
    Coverage {
        elements: rms(&elements),
        intensities: rms(&predicted),
        mean_square_error: mse / trials as f64,
    }
}

/// A truth whose element 0 is dim in half its rows: their phase (the gauge of `A.npy`) is then
/// poorly known, and the written sigmas must carry it.
fn dim_element_zero(ports: usize, elements: usize, probes: usize) -> SyntheticProblem {
    let mut problem = SyntheticProblem::draw_rectangular(ports, elements, probes, 0.0, None, 21).unwrap();
    for p in (0..ports).step_by(2) {
        problem.truth[p * elements] *= 0.05;
    }
    problem
}

/// Under Gaussian read noise the written sigmas (in the gauge of `A`) and the propagated intensity
/// sigmas cover the actual errors: RMS of error / sigma in [0.8, 1.25] over seeded refits.
#[test]
fn uncertainty_covers_the_error_under_read_noise() {
    let (ports, elements) = (4, 6);
    let problem = dim_element_zero(ports, elements, 4 * elements * elements);
    let clean_mean = intensities(&problem.truth, &problem.fields, elements)
        .iter()
        .sum::<f64>()
        / (problem.fields.len() / elements * ports) as f64;
    let sigma = 1e-2 * clean_mean;
    let c = coverage(&problem, NoiseModel::default(), 40, |y, rng| {
        y.iter()
            .map(|v| {
                let e: f64 = StandardNormal.sample(rng);
                v + sigma * e
            })
            .collect()
    });
    assert!((0.8..=1.25).contains(&c.elements), "elements: {}", c.elements);
    assert!((0.8..=1.25).contains(&c.intensities), "intensities: {}", c.intensities);
}

/// Poisson counts of `photons` a frame.
fn poisson(y: &[f64], photons: f64, rng: &mut StdRng) -> Vec<f64> {
    y.iter()
        .map(|v| Poisson::new(v * photons).unwrap().sample(rng) / photons)
        .collect()
}

/// Under photon noise the weighted fit (`--photons`) covers its errors as in the read-noise case,
/// and is more accurate than the unweighted one on the same data (the maximum likelihood).
#[test]
fn photon_weighted_fit_covers_its_error_and_beats_least_squares() {
    let (ports, elements, photons) = (4, 6, 2e3);
    let problem = dim_element_zero(ports, elements, 4 * elements * elements);
    let weighted = NoiseModel {
        photons: Some(photons),
        read_noise: 0.0,
    };
    let c = coverage(&problem, weighted, 40, |y, rng| poisson(y, photons, rng));
    assert!((0.8..=1.25).contains(&c.elements), "elements: {}", c.elements);
    assert!((0.8..=1.25).contains(&c.intensities), "intensities: {}", c.intensities);
    let plain = coverage(&problem, NoiseModel::default(), 40, |y, rng| poisson(y, photons, rng));
    assert!(
        c.mean_square_error < 0.9 * plain.mean_square_error,
        "weighted {:e} against unweighted {:e}",
        c.mean_square_error,
        plain.mean_square_error
    );
}

/// The reweighted fit is the Poisson maximum likelihood: the log-likelihood's gradient
/// `sum_j (y_j / mu_j - 1) dmu_j / da` vanishes at the fitted rows.
#[test]
fn photon_weighted_fit_solves_the_poisson_score_equations() {
    let (ports, elements, photons) = (3, 5, 1e3);
    let problem = SyntheticProblem::draw_rectangular(ports, elements, 60, 0.0, Some(photons), 4).unwrap();
    let noise = NoiseModel {
        photons: Some(photons),
        read_noise: 0.0,
    };
    let fit = characterize(
        "score",
        &probes_of(&problem),
        SolveOptions {
            noise,
            ..SolveOptions::default()
        },
    )
    .unwrap();
    for p in 0..ports {
        let row = fit.row(p);
        let (mut score, mut scale) = (vec![0.0; 2 * elements], 0.0);
        for (f, y) in problem
            .fields
            .chunks_exact(elements)
            .zip(problem.intensities.iter().skip(p).step_by(ports))
        {
            let mu = fit.intensities(f)[p];
            assert!(mu > 1.0 / photons, "a dim probe would be floored");
            let g = lantern_calib::characterization::uncertainty::intensity_gradient(row, f);
            for (s, g) in score.iter_mut().zip(&g) {
                *s += (y / mu - 1.0) * g;
                scale += ((y / mu) * g).abs();
            }
        }
        let norm = score.iter().map(|s| s * s).sum::<f64>().sqrt();
        assert!(norm <= 1e-9 * scale, "port {p}: score {norm:e} of {scale:e}");
    }
}

#[test]
fn too_few_probes_and_missing_basis_probes_are_refused() {
    let n = 4;
    let problem = SyntheticProblem::draw(n, 2 * n - 1, 0.0, 1);
    let refused = ProbeSet::new("probes.npy", n, n, problem.fields.clone(), problem.intensities.clone());
    assert!(
        matches!(refused, Err(CalibError::TooFewProbes { needed: 8, .. })),
        "{refused:?}"
    );
    // The paper's cross terms need K^2 probes.
    let problem = SyntheticProblem::draw(n, n * n - 1, 0.0, 1);
    let paper = characterize("probes.npy", &probes_of(&problem), options(Method::Paper, true));
    assert!(
        matches!(paper, Err(CalibError::TooFewProbes { needed: 16, .. })),
        "{paper:?}"
    );
    let problem = SyntheticProblem::draw(n, 2 * n * n, 0.0, 1);
    let probes = ProbeSet::new(
        "probes.npy",
        n,
        n,
        problem.fields[n * n..].to_vec(),
        problem.intensities[n * n..].to_vec(),
    )
    .unwrap();
    let paper = characterize("probes.npy", &probes, options(Method::Paper, true));
    assert!(
        matches!(paper, Err(CalibError::MissingBasisProbe { element: 0, .. })),
        "{paper:?}"
    );
    let fit = characterize("test", &probes, SolveOptions::default()).unwrap();
    assert!(row_aligned_error(&fit.propagation, &problem.truth, n) <= 1e-9);
}

#[test]
fn rank_deficient_probes_are_refused() {
    let n = 3;
    // Every probe the same field: the lifted design has rank one.
    let fields = vec![C64::new(1.0, 0.5); n * n * n];
    let refused = ProbeSet::new("probes.npy", n, n, fields, vec![1.0; n * n * n]);
    assert!(matches!(refused, Err(CalibError::RankDeficient { .. })), "{refused:?}");
    // Fields that span the elements but whose outer products do not: the lifted design is rank
    // deficient (every probe along one of the basis elements, no cross terms).
    let fields: Vec<C64> = (0..n * n * n)
        .map(|i| C64::new(f64::from(u8::from(i % n == (i / n) % n)), 0.0))
        .collect();
    let probes = ProbeSet::new("probes.npy", n, n, fields, vec![1.0; n * n * n]).unwrap();
    let lifted = characterize("probes.npy", &probes, SolveOptions::default());
    assert!(matches!(lifted, Err(CalibError::RankDeficient { .. })), "{lifted:?}");
}

#[test]
fn bad_noise_models_are_refused() {
    let problem = SyntheticProblem::draw(3, 9, 0.0, 1);
    for noise in [
        NoiseModel {
            photons: Some(0.0),
            read_noise: 0.0,
        },
        NoiseModel {
            photons: Some(1e3),
            read_noise: f64::NAN,
        },
    ] {
        let refused = characterize(
            "probes.npy",
            &probes_of(&problem),
            SolveOptions {
                noise,
                ..SolveOptions::default()
            },
        );
        assert!(refused.is_err(), "{noise:?}");
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(12))]
    #[test]
    fn noise_free_recovery_for_any_size(n in 3usize..12, extra in 0usize..6, seed in 0u64..1000) {
        let k = n + extra;
        let problem = SyntheticProblem::draw_rectangular(n, k, k * k + k, 0.0, None, seed).unwrap();
        let error = error_of(&problem, Method::Lifted, true);
        prop_assert!(error <= 1e-9, "n = {n}, k = {k}: {error:e}");
        let error = error_of(&problem, Method::Paper, false);
        prop_assert!(error <= 1e-9, "paper, n = {n}, k = {k}: {error:e}");
    }
}
