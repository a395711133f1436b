//! The Cramer-Rao bound against the Monte-Carlo errors of an efficient estimator, against the
//! inverse of the Fisher matrix, and above the quantum limit.

use lantern_design::figures_of_merit::{cramer_rao_bound_rad, fisher_information, quantum_limit_rad};
use lantern_design::{Fidelity, LanternDesign, MeritSettings, figures_of_merit};
use lantern_model::LanternModel;
use lantern_model::Reconstructor;
use lantern_model::dense::{Regularisation, regularised_pseudo_inverse};
use lantern_model::gradient_retrieval::{GradientRetrieval, GradientSettings, Weighting};
use rand::SeedableRng;
use rand::rngs::StdRng;
use rand_distr::{Distribution, Poisson};

/// A small lantern: the 6-port preset as an ideal lantern, 16 pupil pixels, tip, tilt, focus.
fn small_model() -> LanternModel {
    let design = LanternDesign {
        sensed_nolls: vec![2, 3, 4],
        ..LanternDesign::preset(6).unwrap()
    };
    Fidelity::Ideal { unitary_seed: 3 }
        .model(
            &design.geometry().unwrap(),
            design.injection(16).unwrap(),
            &design.sensed_nolls,
            None,
            &|| {},
        )
        .unwrap()
}

#[test]
fn crb_matches_the_monte_carlo_error_of_maximum_likelihood() {
    let model = small_model();
    let photons = 1e7;
    let crb = cramer_rao_bound_rad(&model, photons);
    let flat = model.intensities(&[0.0; 3]);
    // Weighted least squares with Poisson weights: the maximum-likelihood estimate at high counts,
    // asymptotically efficient.
    let solver = GradientRetrieval::new(
        &model,
        GradientSettings {
            extra_starts: 0,
            weighting: Weighting::Photon { floor: 1e-12 },
            ..GradientSettings::default()
        },
        None,
    );
    let mut rng = StdRng::seed_from_u64(11);
    let trials = 20_000;
    let mut squared = 0.0;
    for _ in 0..trials {
        let measured: Vec<f64> = flat
            .iter()
            .map(|&i| Poisson::new(photons * i).unwrap().sample(&mut rng) / photons)
            .collect();
        let estimate = solver.reconstruct(&measured).unwrap();
        squared += estimate.iter().map(|a| a * a).sum::<f64>();
    }
    let rms = (squared / trials as f64).sqrt();
    // The RMS of 20,000 draws of a 3-mode error is known to about 1/sqrt(2 * 3 * 20000) = 0.3 %:
    // the 2 % that docs/design.md states is six of those.
    println!("Monte-Carlo RMS / CRB = {:.4}", rms / crb);
    assert!((rms / crb - 1.0).abs() < 0.02, "Monte-Carlo {rms:.4e} vs CRB {crb:.4e}");
}

#[test]
fn crb_is_the_root_trace_of_the_inverse_fisher_matrix_and_scales_with_photons() {
    let model = small_model();
    let f = fisher_information(&model, 1e4);
    let inverse = regularised_pseudo_inverse(&f, 3, 3, Regularisation::Cutoff { fraction: 1e-14 }).unwrap();
    let trace: f64 = (0..3).map(|i| inverse.matrix[i * 3 + i]).sum();
    let crb = cramer_rao_bound_rad(&model, 1e4);
    assert!((crb - trace.sqrt()).abs() < 1e-9 * crb, "{crb} vs {}", trace.sqrt());
    let crb_100 = cramer_rao_bound_rad(&model, 1e6);
    assert!((crb / crb_100 - 10.0).abs() < 1e-9);
}

#[test]
fn no_lantern_beats_the_quantum_limit() {
    let model = small_model();
    for photons in [1e3, 1e5] {
        let crb = cramer_rao_bound_rad(&model, photons);
        let limit = quantum_limit_rad(&model, photons);
        // Unit-RMS modes: the limit is close to sqrt(M / 4N).
        let expected = (3.0 / (4.0 * photons)).sqrt();
        assert!((limit / expected - 1.0).abs() < 0.05, "{limit} vs {expected}");
        assert!(crb > limit, "{crb} <= {limit}");
    }
}

#[test]
fn figures_are_reproducible_and_the_throughput_is_the_models() {
    let model = small_model();
    let settings = MeritSettings {
        range_samples: 8,
        ..MeritSettings::default()
    };
    let a = figures_of_merit(&model, &settings).unwrap();
    let b = figures_of_merit(&model, &settings).unwrap();
    assert_eq!(a, b);
    assert_eq!(a.throughput, model.flat_throughput());
    assert!(a.condition_number >= 1.0);
    assert!(a.range_rms_rad.is_finite());
    let bad = MeritSettings {
        photons: -1.0,
        ..settings
    };
    assert!(figures_of_merit(&model, &bad).is_err());
}

/// The range figure against a plain recomputation: the same mixtures (`random_mixtures`), each
/// reconstructed by the gradient solver warm-started from the linear one, the RMS over them; and
/// its small-signal limit, where the noise-free solver inverts the model exactly.
#[test]
fn range_figure_is_the_rms_error_of_the_warm_started_gradient_solver() {
    use lantern_design::figures_of_merit::{random_mixtures, range_rms_rad};
    use lantern_design::lantern_calib::LinearReconstructor;
    let model = small_model();
    let settings = MeritSettings {
        range_samples: 12,
        range_input_rms_rad: 0.8,
        ..MeritSettings::default()
    };
    let linear = LinearReconstructor::calibrate(&model, 0.01, Regularisation::Cutoff { fraction: 1e-3 }).unwrap();
    let solver = GradientRetrieval::new(
        &model,
        GradientSettings {
            extra_starts: settings.range_extra_starts,
            seed: settings.seed,
            ..GradientSettings::default()
        },
        Some(&linear),
    );
    let truth = random_mixtures(12, 3, 0.8, settings.seed);
    let mut squared = 0.0;
    for a in truth.chunks_exact(3) {
        let recovered = solver.reconstruct(&model.intensities(a)).unwrap();
        squared += recovered.iter().zip(a).map(|(r, t)| (r - t) * (r - t)).sum::<f64>();
    }
    let plain = (squared / 12.0).sqrt();
    let figure = range_rms_rad(&model, &settings).unwrap();
    println!("range residual at 0.8 rad: {figure:.4e} (plain loop {plain:.4e})");
    assert!(
        (figure - plain).abs() <= 1e-12 * plain.max(1e-300),
        "{figure} vs {plain}"
    );
    let small = MeritSettings {
        range_input_rms_rad: 1e-3,
        ..settings
    };
    let limit = range_rms_rad(&model, &small).unwrap();
    assert!(limit < 1e-7, "small-signal residual {limit:e} of a 1e-3 rad input");
    assert!(figure > 10.0 * limit, "{figure:e} vs {limit:e}");
}

/// A throughput above 1 (a broken extrapolation gave up to 2.38 on a coarse design level) is refused
/// with its reason; one within the extrapolation's tolerance, and a lossy one, pass.
#[test]
fn more_light_out_than_in_is_refused() {
    use lantern_design::figures_of_merit::check_throughput;
    assert_eq!(check_throughput(0.9).unwrap(), 0.9);
    assert_eq!(check_throughput(1.0005).unwrap(), 1.0005);
    for bad in [1.56, f64::NAN, -0.1] {
        let e = check_throughput(bad).unwrap_err().to_string();
        assert!(e.contains("flat throughput") && e.contains("passive"), "{e}");
    }
}
