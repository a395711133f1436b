//! Plan -> simulate -> fit on the paper's lantern optics: with the model's square basis on the
//! ideal lantern itself (the fitted `A` is the lantern's own, up to row phases), and with the
//! entrance basis on lanterns the plan knows nothing of (the fitted model predicts their
//! intensities, where the square basis cannot).

use lantern_calib::characterization::row_aligned_error;
use lantern_calib::entrance_basis::{EntranceBasis, EntranceBasisSpec};
use lantern_calib::fitting_basis::FittingBasis;
use lantern_calib::probe_plan::{ProbePlan, query_commands};
use lantern_calib::screen_comparison::{ScreenSpec, compare_on_screens};
use lantern_calib::simulation::{BenchNoise, simulate_intensities};
use lantern_calib::{CalibError, ProbeSet, SolveOptions, characterize};
use lantern_model::ideal_lantern::IdealLanternSpec;
use lantern_model::{C64, Injection, LanternModel, LanternOptics};
use rand::SeedableRng;

const PUPIL_PIXELS: usize = 24;

/// A 19-port ideal lantern (entrance `spec`, unitary from `seed`) on a coarse pupil, sensing
/// Noll 2..=modes+1.
fn lantern(spec: IdealLanternSpec, modes: usize, seed: u64) -> LanternModel {
    let injection = Injection {
        pupil_pixels: PUPIL_PIXELS,
        ..Injection::default()
    };
    let lantern = spec.build(1.55, seed).unwrap();
    let nolls: Vec<usize> = (2..2 + modes).collect();
    LanternOptics::new(injection, &nolls, lantern.basis, lantern.propagation)
        .unwrap()
        .collapse()
        .unwrap()
}

fn ideal_model(modes: usize) -> LanternModel {
    lantern(IdealLanternSpec::default(), modes, 2)
}

fn rng(seed: u64) -> rand::rngs::StdRng {
    rand::rngs::StdRng::seed_from_u64(seed)
}

#[test]
fn plan_simulate_fit_recovers_the_ideal_lantern() {
    let model = ideal_model(19);
    let (n, m) = (model.n_ports(), model.n_modes());
    let basis = FittingBasis::new("ideal", &model, 1.0).unwrap();
    let mut commands = basis.commands.clone();
    commands.extend(query_commands(n * n, n - 1, m, (1.0, 1.0), &mut rng(7)).unwrap());
    let coordinates = basis.coordinates(&model).unwrap();
    let plan = ProbePlan::new("ideal", &coordinates, commands).unwrap();
    let noise = BenchNoise {
        read_noise: 0.0,
        photons: None,
        seed: 1,
    };
    let y = simulate_intensities(&model, &plan.commands, noise).unwrap();
    let probes = ProbeSet::new("plan", n, n, plan.fields.clone(), y).unwrap();
    let fit = characterize("plan", &probes, SolveOptions::default()).unwrap();

    // Column k of the truth: the lantern's port amplitudes of basis probe k (A G, independently
    // of the fitting-basis inverse).
    let columns: Vec<Vec<C64>> = basis
        .commands
        .chunks_exact(m)
        .map(|c| {
            let mut ws = model.workspace();
            model.port_amplitudes_with(c, &mut ws).to_vec()
        })
        .collect();
    let truth: Vec<C64> = (0..n * n).map(|i| columns[i % n][i / n]).collect();
    let error = row_aligned_error(&fit.propagation, &truth, n);
    assert!(error <= 1e-8, "{error:e}");

    // The fitted lantern predicts intensities of new aberrations.
    let fitted = coordinates.followed_by(&fit.propagation, n).unwrap();
    for s in 0..5 {
        let c: Vec<f64> = (0..m).map(|i| 0.3 * ((i * 7 + s * 3) as f64).sin()).collect();
        let (want, got) = (model.intensities(&c), fitted.intensities(&c));
        for (w, g) in want.iter().zip(&got) {
            assert!((w - g).abs() <= 1e-9 * want.iter().sum::<f64>(), "{w} vs {g}");
        }
    }
}

/// A bench through the entrance basis planned on `optics`; the fitted model's median and worst
/// relative intensity difference from the bench on new screens.
fn entrance_fit(optics: &LanternModel, bench: &LanternModel, extra: usize, probes: usize) -> (f64, f64) {
    let (n, m) = (optics.n_ports(), optics.n_modes());
    let commands = query_commands(probes, n - 1, m, (0.0, 1.0), &mut rng(3)).unwrap();
    let spec = EntranceBasisSpec {
        extra_elements: extra,
        ..EntranceBasisSpec::default()
    };
    let basis = EntranceBasis::new("ideal", optics, 6.5, spec, &commands).unwrap();
    assert_eq!(basis.guided, 23, "every guided LP mode of the V = 9.37 entrance");
    let plan = ProbePlan::new("entrance", &basis.coordinates, commands).unwrap();
    let noise = BenchNoise {
        read_noise: 0.0,
        photons: None,
        seed: 1,
    };
    let y = simulate_intensities(bench, &plan.commands, noise).unwrap();
    let probes = ProbeSet::new("bench", bench.n_ports(), basis.len(), plan.fields.clone(), y).unwrap();
    let fit = characterize("bench", &probes, SolveOptions::default()).unwrap();
    let fitted = basis
        .coordinates
        .followed_by(&fit.propagation, bench.n_ports())
        .unwrap();
    let c = compare_on_screens(&fitted, bench, &ScreenSpec::in_modes(100, (0.1, 1.0), 5)).unwrap();
    (c.intensity_median, c.intensity_max)
}

/// The paper's square basis made on `optics` (its SVD screens and flat, then queries of 1 rad
/// RMS, 2 N^2 probes), noise free: the fitted model's median relative intensity difference from
/// the bench on new screens.
fn square_fit(optics: &LanternModel, bench: &LanternModel) -> f64 {
    let n = optics.n_ports();
    let basis = FittingBasis::new("ideal", optics, 1.0).unwrap();
    let mut commands = basis.commands.clone();
    commands.extend(query_commands(2 * n * n - n, n - 1, optics.n_modes(), (1.0, 1.0), &mut rng(7)).unwrap());
    let coordinates = basis.coordinates(optics).unwrap();
    let plan = ProbePlan::new("square", &coordinates, commands).unwrap();
    let noise = BenchNoise {
        read_noise: 0.0,
        photons: None,
        seed: 1,
    };
    let y = simulate_intensities(bench, &plan.commands, noise).unwrap();
    let probes = ProbeSet::new("square", n, n, plan.fields.clone(), y).unwrap();
    let fit = characterize("square", &probes, SolveOptions::default()).unwrap();
    let fitted = coordinates.followed_by(&fit.propagation, n).unwrap();
    compare_on_screens(&fitted, bench, &ScreenSpec::in_modes(100, (0.1, 1.0), 5))
        .unwrap()
        .intensity_median
}

/// A lantern whose 19 ports accept another 19-dimensional subspace of the entrance's 23 guided
/// modes than the model's (the first 19 ports of a 23-port ideal lantern): the square basis made on
/// the model misses it by percents, the entrance basis represents it exactly.
#[test]
fn entrance_basis_represents_any_lantern_in_the_guided_span() {
    let optics = ideal_model(18);
    let all_guided = lantern(
        IdealLanternSpec {
            ports: 23,
            ..IdealLanternSpec::default()
        },
        18,
        9,
    );
    let first_19: Vec<C64> = (0..19 * 23)
        .map(|i| C64::new(f64::from(u8::from(i % 23 == i / 23)), 0.0))
        .collect();
    let bench = all_guided.followed_by(&first_19, 19).unwrap();
    let square = square_fit(&optics, &bench);
    assert!(square > 1e-2, "square {square:e}");
    let (median, worst) = entrance_fit(&optics, &bench, 0, 1100);
    assert!(worst <= 1e-8, "median {median:e}, worst {worst:e}");
}

/// No inverse crime: a bench whose entrance is not the nominal one (radius 5 % larger, so its
/// ports accept fields outside the nominal guided span). The entrance basis's principal components
/// beyond the guided modes reach them: 14 times better than the square basis on the same number of
/// probes (2 N^2), 3.7 times better than the guided modes alone (measured, noise free).
#[test]
fn entrance_basis_reaches_beyond_the_guided_span() {
    let optics = ideal_model(18);
    let other = IdealLanternSpec {
        entrance_radius_um: 18.5 * 1.05,
        ..IdealLanternSpec::default()
    };
    let bench = lantern(other, 18, 9);
    let probes = 2 * 19 * 19;
    let square = square_fit(&optics, &bench);
    let (guided_only, _) = entrance_fit(&optics, &bench, 0, probes);
    let (median, _) = entrance_fit(&optics, &bench, 12, probes);
    assert!(square > 2e-3, "square {square:e}");
    assert!(median < 0.15 * square, "entrance {median:e}, square {square:e}");
    assert!(
        median < 0.5 * guided_only,
        "entrance {median:e}, guided modes alone {guided_only:e}"
    );
}

#[test]
fn a_model_with_too_few_modes_or_other_optics_is_refused() {
    let model = ideal_model(9);
    let refused = FittingBasis::new("m.npz", &model, 1.0);
    assert!(
        matches!(
            refused,
            Err(CalibError::TooFewModes {
                modes: 9,
                needed: 18,
                ..
            })
        ),
        "{refused:?}"
    );
    // Modes that are not the Zernikes Noll 2..: the entrance basis cannot compute their fields.
    let model = ideal_model(18);
    let commands = query_commands(200, 18, 18, (0.0, 1.0), &mut rng(1)).unwrap();
    let scrambled = model
        .with_modes(model.modes().iter().map(|z| 1.1 * z).collect())
        .unwrap();
    let refused = EntranceBasis::new("m.npz", &scrambled, 6.5, EntranceBasisSpec::default(), &commands);
    assert!(
        matches!(&refused, Err(e) if e.to_string().contains("m.npz") && e.to_string().contains("Zernikes")),
        "{refused:?}"
    );
    // Fewer probes than the 2K reals of a row.
    let refused = EntranceBasis::new("m.npz", &model, 6.5, EntranceBasisSpec::default(), &commands[..40 * 18]);
    assert!(
        matches!(refused, Err(CalibError::TooFewProbes { needed: 100, .. })),
        "{refused:?}"
    );
}
