//! The reconstructors on the paper's ideal lantern: the linear one is exact to first order, the
//! gradient one recovers random aberrations to 1e-8, and bad frames are refused.

use lantern_calib::{LinearReconstructor, Regularisation};
use lantern_model::gradient_retrieval::{GradientRetrieval, GradientSettings};
use lantern_model::ideal_lantern::IdealLanternSpec;
use lantern_model::{Injection, LanternModel, LanternOptics, Reconstructor};
use rand::SeedableRng;
use rand::rngs::StdRng;
use rand_distr::{Distribution, Uniform};

fn paper_model() -> LanternModel {
    let injection = Injection::default();
    let lantern = IdealLanternSpec::default().build(1.55, 1).unwrap();
    let nolls: Vec<usize> = (2..=10).collect();
    LanternOptics::new(injection, &nolls, lantern.basis, lantern.propagation)
        .unwrap()
        .collapse()
        .unwrap()
}

fn norm(v: &[f64]) -> f64 {
    v.iter().map(|x| x * x).sum::<f64>().sqrt()
}

/// The paper's draw: a uniform coefficient per mode, rescaled to an RMS drawn from [0, max].
fn draw(rng: &mut StdRng, m: usize, max_rms: f64) -> Vec<f64> {
    let c: Vec<f64> = (0..m).map(|_| Uniform::new(-1.0, 1.0).unwrap().sample(rng)).collect();
    let rms = Uniform::new(0.0, max_rms).unwrap().sample(rng);
    let n = norm(&c);
    c.iter().map(|v| v * rms / n).collect()
}

#[test]
fn linear_reconstruction_is_exact_to_first_order() {
    let model = paper_model();
    let linear = LinearReconstructor::calibrate(&model, 1e-4, Regularisation::Cutoff { fraction: 1e-6 }).unwrap();
    let direction: Vec<f64> = (0..9).map(|i| ((i as f64 + 1.0) * 0.7).sin()).collect();
    let unit = norm(&direction);
    let error_at = |amplitude: f64| -> f64 {
        let c: Vec<f64> = direction.iter().map(|v| v * amplitude / unit).collect();
        let recovered = linear.reconstruct(&model.intensities(&c)).unwrap();
        norm(&recovered.iter().zip(&c).map(|(a, b)| a - b).collect::<Vec<_>>())
    };
    let (e1, e2) = (error_at(2e-3), error_at(1e-3));
    assert!(e1 / 2e-3 < 1e-2, "relative error {}", e1 / 2e-3);
    // The residual is the quadratic term: halving the input quarters it.
    assert!((e1 / e2 - 4.0).abs() < 0.4, "error ratio {}", e1 / e2);
}

#[test]
fn gradient_retrieval_recovers_random_aberrations_to_1e8() {
    let model = paper_model();
    let linear = LinearReconstructor::calibrate(&model, 1e-3, Regularisation::Cutoff { fraction: 1e-6 }).unwrap();
    let solver = GradientRetrieval::new(&model, GradientSettings::default(), Some(&linear));
    let mut rng = StdRng::seed_from_u64(5);
    for _ in 0..10 {
        let c = draw(&mut rng, 9, 0.5);
        let recovered = solver.reconstruct(&model.intensities(&c)).unwrap();
        let err = norm(&recovered.iter().zip(&c).map(|(a, b)| a - b).collect::<Vec<_>>());
        assert!(err < 1e-8, "|c| = {:.3}: error {err:e}", norm(&c));
    }
}

/// Photon noise given (`noise_photons`): the solve stops at the first iterate whose misfit is
/// the noise's own, `sum_n d_n / (2 P)`, which is what the true coefficients' misfit is on
/// average over Poisson draws (checked here on 400 draws, to 5 %; read flux-matched the truth's
/// misfit is `1 - sum_n pi_n^2` of it, which the threshold leaves out); the iterate before it is
/// not within it; the solve to convergence goes on (a lower misfit, more iterations). Whether
/// stopping there helps is a property of the start and the loop, measured in docs/results.md.
#[test]
fn gradient_retrieval_stops_where_the_photon_noise_explains_the_ports() {
    use lantern_model::gradient_retrieval::Stop;
    use lantern_model::shot_noise::draw_photon_counts;
    let model = paper_model();
    let photons = 200.0;
    let settings = |noise_photons| GradientSettings {
        extra_starts: 0,
        twin_image: false,
        noise_photons,
        ..GradientSettings::default()
    };
    let at_noise = GradientRetrieval::new(&model, settings(Some(photons)), None);
    let converged = GradientRetrieval::new(&model, settings(None), None);
    let weights = vec![1.0; 19];
    let mut rng = StdRng::seed_from_u64(8);
    let (mut truth_misfit, mut threshold, mut stopped) = (0.0, 0.0, 0);
    // The same ports read flux-matched: the truth's misfit against the model scaled to the
    // measured total, and the threshold times (1 - sum_n pi_n^2), the scale's degree of freedom.
    let (mut matched_misfit, mut matched_threshold) = (0.0, 0.0);
    let frames = 400;
    for k in 0..frames {
        let c = draw(&mut rng, 9, 0.5);
        let clean = model.intensities(&c);
        let mut y = clean.clone();
        draw_photon_counts(&mut y, photons, &mut rng);
        let noise_misfit = 0.5 * y.iter().sum::<f64>() / photons;
        truth_misfit += 0.5 * clean.iter().zip(&y).map(|(a, b)| (a - b).powi(2)).sum::<f64>();
        threshold += noise_misfit;
        let (measured, modelled): (f64, f64) = (y.iter().sum(), clean.iter().sum());
        matched_misfit += 0.5
            * clean
                .iter()
                .zip(&y)
                .map(|(a, b)| (a * measured / modelled - b).powi(2))
                .sum::<f64>();
        let shares_squared: f64 = clean.iter().map(|v| (v / modelled).powi(2)).sum();
        matched_threshold += noise_misfit * (1.0 - shares_squared);
        if k % 20 != 0 {
            continue;
        }
        // From flat, on a tenth of the frames.
        let flat = vec![0.0; 9];
        let a = at_noise.solve_reported(&flat, &y, &weights);
        let b = converged.solve_reported(&flat, &y, &weights);
        assert!(a.misfit < noise_misfit, "frame {k}: {:e} vs {noise_misfit:e}", a.misfit);
        if a.iterations > 0 {
            assert_eq!(a.stop, Stop::WithinNoise, "frame {k}");
            stopped += 1;
        }
        assert!(
            b.misfit < a.misfit,
            "frame {k}: the converged solve fits the noise further"
        );
        assert!(b.iterations > a.iterations, "frame {k}");
        if a.iterations > 0 {
            // The first iterate within the noise: one iteration fewer is not.
            let earlier = GradientRetrieval::new(
                &model,
                GradientSettings {
                    max_iterations: a.iterations - 1,
                    ..settings(Some(photons))
                },
                None,
            )
            .solve_reported(&flat, &y, &weights);
            assert!(earlier.misfit >= noise_misfit, "frame {k}: stopped late");
        }
    }
    assert!(stopped > 0, "some frame's flat start does not explain its ports");
    let ratio = truth_misfit / threshold;
    assert!(
        (0.95..1.05).contains(&ratio),
        "the truth's mean misfit over the threshold: {ratio}"
    );
    let matched = matched_misfit / matched_threshold;
    assert!(
        (0.95..1.05).contains(&matched),
        "flux-matched: the truth's mean misfit over (1 - sum pi^2) of the threshold: {matched}"
    );
}

/// Ports that no coefficients explain (a 2 % pattern the modes cannot make, as a residual's halo
/// or noise leaves), read absolute and flux-matched: the solver stops at the minimum by its
/// relative test, in fewer iterations than the run to the end (the test off, until the steps
/// stall), and where that run ends.
#[test]
fn gradient_retrieval_stops_at_a_minimum_that_does_not_fit_the_ports() {
    use lantern_model::PortFlux;
    use lantern_model::gradient_retrieval::Stop;
    let model = paper_model();
    for flux in [PortFlux::Absolute, PortFlux::Matched] {
        let linear =
            LinearReconstructor::calibrate_reading(&model, 0.01, Regularisation::Cutoff { fraction: 1e-3 }, flux)
                .unwrap();
        let settings = |relative_tolerance| GradientSettings {
            extra_starts: 0,
            relative_tolerance,
            flux,
            ..GradientSettings::default()
        };
        let early = GradientRetrieval::new(&model, settings(1e-10), Some(&linear));
        let to_the_end = GradientRetrieval::new(&model, settings(0.0), Some(&linear));
        let mut rng = StdRng::seed_from_u64(5);
        let weights = vec![1.0; 19];
        for k in 0..8 {
            let c = draw(&mut rng, 9, 0.5);
            let y: Vec<f64> = model
                .intensities(&c)
                .iter()
                .enumerate()
                .map(|(i, v)| v * (1.0 + 0.02 * ((i * 7 + k) as f64).sin()))
                .collect();
            let start = linear.reconstruct(&y).unwrap();
            let a = early.solve_reported(&start, &y, &weights);
            let b = to_the_end.solve_reported(&start, &y, &weights);
            assert!(
                b.misfit > 1e-10,
                "{flux:?}: the ports must not be explained: {:e}",
                b.misfit
            );
            assert_eq!(a.stop, Stop::Converged, "{flux:?} frame {k}");
            assert_ne!(b.stop, Stop::Converged, "{flux:?} frame {k}");
            assert!(
                a.iterations < b.iterations,
                "{flux:?} frame {k}: {} against {}",
                a.iterations,
                b.iterations
            );
            let gap = norm(
                &a.coefficients
                    .iter()
                    .zip(&b.coefficients)
                    .map(|(p, q)| p - q)
                    .collect::<Vec<_>>(),
            );
            assert!(gap < 1e-6, "{flux:?} frame {k}: {gap:e} rad from the run to the end");
            assert!(
                (a.misfit - b.misfit).abs() <= 1e-9 * b.misfit,
                "{flux:?} frame {k}: misfit {:e} against {:e}",
                a.misfit,
                b.misfit
            );
        }
    }
}

#[test]
fn frames_are_checked() {
    let model = paper_model();
    let linear = LinearReconstructor::calibrate(&model, 1e-3, Regularisation::Tikhonov { lambda: 1e-3 }).unwrap();
    assert!(linear.reconstruct(&[0.1; 18]).unwrap_err().to_string().contains("[19]"));
    let mut frame = model.intensities(&[0.0; 9]);
    frame[4] = f64::NAN;
    assert!(
        linear
            .reconstruct(&frame)
            .unwrap_err()
            .to_string()
            .contains("non-finite")
    );
    // Bench data after background subtraction: slightly negative values are fine.
    frame[4] = -1e-4;
    assert_eq!(linear.reconstruct(&frame).unwrap().len(), 9);
    assert!(linear.reconstruct_batch(&[0.0; 19 * 3 + 1]).is_err());
    assert_eq!(linear.reconstruct_batch(&vec![0.05; 19 * 3]).unwrap().len(), 27);
}

/// Gerchberg-Saxton is biased by the lantern's spatial filtering (the true phase is not its fixed
/// point), as the paper found, but on the paper's draw it beats the linear reconstructor.
#[test]
fn gerchberg_saxton_beats_linear_on_mixtures() {
    use lantern_model::gerchberg_saxton::{GerchbergSaxton, GsSettings};
    let model = paper_model();
    let linear = LinearReconstructor::calibrate(&model, 1e-2, Regularisation::Cutoff { fraction: 1e-3 }).unwrap();
    let gs = GerchbergSaxton::new(&model, GsSettings::default(), None).unwrap();
    let mut rng = StdRng::seed_from_u64(11);
    let (mut e_linear, mut e_gs) = (0.0, 0.0);
    for _ in 0..40 {
        let c = draw(&mut rng, 9, 1.0);
        let y = model.intensities(&c);
        let err = |r: Vec<f64>| r.iter().zip(&c).map(|(a, b)| (a - b).powi(2)).sum::<f64>();
        e_linear += err(linear.reconstruct(&y).unwrap());
        e_gs += err(gs.reconstruct(&y).unwrap());
    }
    let (rms_linear, rms_gs) = ((e_linear / 40.0).sqrt(), (e_gs / 40.0).sqrt());
    assert!(
        rms_gs < 0.85 * rms_linear,
        "GS {rms_gs:.3} rad vs linear {rms_linear:.3} rad"
    );
}

/// The model compared at a total flux `F`, `y~ = F I / S`: its Jacobian against central
/// differences of the scaled intensities.
#[test]
fn the_flux_matched_jacobian_is_the_derivative_of_the_scaled_model() {
    use lantern_model::port_flux::{match_jacobian_to_flux, scale_to_flux};
    let model = paper_model();
    let (n, m, flux) = (19, 9, 0.7);
    let c = draw(&mut StdRng::seed_from_u64(3), m, 0.8);
    let (mut y, mut j) = model.jacobian(&c);
    match_jacobian_to_flux(&mut y, &mut j, m, flux);
    assert!((y.iter().sum::<f64>() - flux).abs() < 1e-14);
    let scaled = |c: &[f64]| {
        let mut y = model.intensities(c);
        scale_to_flux(&mut y, flux);
        y
    };
    let h = 1e-5;
    let mut worst: f64 = 0.0;
    for a in 0..m {
        let (mut plus, mut minus) = (c.clone(), c.clone());
        plus[a] += h;
        minus[a] -= h;
        let (yp, ym) = (scaled(&plus), scaled(&minus));
        for i in 0..n {
            worst = worst.max(((yp[i] - ym[i]) / (2.0 * h) - j[i * m + a]).abs());
        }
    }
    let scale = j.iter().fold(0.0f64, |s, v| s.max(v.abs()));
    assert!(worst < 1e-7 * scale, "worst difference {worst:e} of {scale:e}");
}

/// Flux-matched, the linear, gradient and Gerchberg-Saxton reconstructors read the same
/// coefficients from ports lowered alike (light lost outside the lantern's modes) as from the
/// ports themselves; on absolute intensities the same drop reads as aberration.
#[test]
fn flux_matched_reconstructors_read_the_ports_shape() {
    use lantern_model::PortFlux;
    use lantern_model::gerchberg_saxton::{GerchbergSaxton, GsSettings};
    let model = paper_model();
    let cutoff = Regularisation::Cutoff { fraction: 1e-3 };
    let linear = LinearReconstructor::calibrate_reading(&model, 1e-2, cutoff, PortFlux::Matched).unwrap();
    let absolute = LinearReconstructor::calibrate(&model, 1e-2, cutoff).unwrap();
    let settings = |flux| GradientSettings {
        flux,
        extra_starts: 4,
        ..GradientSettings::default()
    };
    let gradient = GradientRetrieval::new(&model, settings(PortFlux::Matched), Some(&linear));
    let gradient_absolute = GradientRetrieval::new(&model, settings(PortFlux::Absolute), Some(&absolute));
    let gs = GerchbergSaxton::new(&model, GsSettings::default(), Some(&linear)).unwrap();
    // The flux-matched interaction matrix is the scaled model's Jacobian at flat (push-pull of
    // 1e-4 rad: second order, to 1e-7 of its largest element).
    let fine = LinearReconstructor::calibrate_reading(&model, 1e-4, cutoff, PortFlux::Matched).unwrap();
    let (mut y0, mut j0) = model.jacobian(&[0.0; 9]);
    let flat: f64 = y0.iter().sum();
    lantern_model::port_flux::match_jacobian_to_flux(&mut y0, &mut j0, 9, flat);
    let largest = j0.iter().fold(0.0f64, |s, v| s.max(v.abs()));
    for (a, b) in fine.interaction.iter().zip(&j0) {
        assert!((a - b).abs() < 1e-7 * largest, "{a} vs {b}");
    }
    let mut rng = StdRng::seed_from_u64(21);
    for _ in 0..5 {
        let c = draw(&mut rng, 9, 0.5);
        let y = model.intensities(&c);
        let lowered: Vec<f64> = y.iter().map(|v| 0.8 * v).collect();
        let difference = |a: Vec<f64>, b: Vec<f64>| norm(&a.iter().zip(&b).map(|(x, y)| x - y).collect::<Vec<_>>());
        let recovered = gradient.reconstruct(&lowered).unwrap();
        assert!(difference(recovered, c.clone()) < 1e-6, "gradient, flux-matched");
        assert!(difference(gradient_absolute.reconstruct(&lowered).unwrap(), c.clone()) > 1e-2);
        assert!(difference(linear.reconstruct(&lowered).unwrap(), linear.reconstruct(&y).unwrap()) < 1e-12);
        assert!(
            difference(
                absolute.reconstruct(&lowered).unwrap(),
                absolute.reconstruct(&y).unwrap()
            ) > 1e-2
        );
        assert!(difference(gs.reconstruct(&lowered).unwrap(), gs.reconstruct(&y).unwrap()) < 1e-9);
    }
}
