//! Plan -> simulate -> fit on the paper's ideal lantern: the fitted `A` is the lantern's own
//! (up to row phases), and the fitted model predicts the lantern's intensities.

use lantern_calib::characterization::row_aligned_error;
use lantern_calib::fitting_basis::FittingBasis;
use lantern_calib::probe_plan::ProbePlan;
use lantern_calib::simulation::{BenchNoise, simulate_intensities};
use lantern_calib::{CalibError, ProbeSet, SolveOptions, characterize};
use lantern_model::ideal_lantern::IdealLanternSpec;
use lantern_model::{C64, Injection, LanternModel, LanternOptics};

/// The paper's 19-port ideal lantern on a coarse pupil, sensing Noll 2..=20.
fn ideal_model(modes: usize) -> LanternModel {
    let injection = Injection {
        pupil_pixels: 24,
        ..Injection::default()
    };
    let lantern = IdealLanternSpec::default().build(1.55, 2).unwrap();
    let nolls: Vec<usize> = (2..2 + modes).collect();
    LanternOptics::new(injection, &nolls, lantern.basis, lantern.propagation)
        .unwrap()
        .collapse()
        .unwrap()
}

#[test]
fn plan_simulate_fit_recovers_the_ideal_lantern() {
    let model = ideal_model(19);
    let n = model.n_ports();
    let basis = FittingBasis::new("ideal", &model, 1.0).unwrap();
    let plan = ProbePlan::new("ideal", &model, &basis, n * n + n, 1.0, 7).unwrap();
    let noise = BenchNoise {
        read_noise: 0.0,
        photons: None,
        seed: 1,
    };
    let y = simulate_intensities(&model, &plan.commands, noise).unwrap();
    let probes = ProbeSet::new("plan", n, plan.fields.clone(), y).unwrap();
    let fit = characterize("plan", &probes, SolveOptions::default()).unwrap();

    // Column k of the truth: the lantern's port amplitudes of basis probe k (A G, independently
    // of the fitting-basis inverse).
    let m = model.n_modes();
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
    let fitted = LanternModel::new(
        model.pupil_pixels(),
        model.pupil_amplitude().to_vec(),
        model.modes().to_vec(),
        basis.projector(&model).unwrap(),
        fit.propagation.clone(),
        model.wavelength_m(),
    )
    .unwrap();
    for s in 0..5 {
        let c: Vec<f64> = (0..m).map(|i| 0.3 * ((i * 7 + s * 3) as f64).sin()).collect();
        let (want, got) = (model.intensities(&c), fitted.intensities(&c));
        for (w, g) in want.iter().zip(&got) {
            assert!((w - g).abs() <= 1e-9 * want.iter().sum::<f64>(), "{w} vs {g}");
        }
    }
}

#[test]
fn a_model_with_too_few_modes_is_refused() {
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
}
