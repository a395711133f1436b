//! The closed loop end to end on a small system: the lantern corrects the NCPA that the pyramid
//! cannot see, and the loop is deterministic.

use lantern_calib::{LinearReconstructor, Regularisation};
use lantern_loop::closed_loop::{AoSystem, Configuration, ControlSpec, LoopRun};
use lantern_loop::lantern_wfs::LanternWfs;
use lantern_loop::modal_dm::ModalDm;
use lantern_loop::pupil::{Pupil, TelescopeSpec};
use lantern_loop::pyramid::{ModulatedPyramid, PyramidSpec};
use lantern_loop::pyramid_calibration::{PyramidCalibrationSpec, PyramidReconstructor};
use lantern_loop::pyramid_reference::PyramidReference;
use lantern_loop::scenario::{NcpaSpec, TurbulenceSpec};
use lantern_loop::turbulence::{InfinitePhaseScreen, ScreenSpec};
use lantern_model::ideal_lantern::IdealLanternSpec;
use lantern_model::{Injection, LanternModel, LanternOptics, PortFlux, Reconstructor};
use num_complex::Complex64 as C64;

const PUPIL: usize = 40;
const FOCUS: usize = 2; // DM mode index of Noll 4.

fn ideal_lantern(pixels: usize) -> LanternModel {
    ideal_lantern_of_seed(pixels, 1)
}

fn ideal_lantern_of_seed(pixels: usize, seed: u64) -> LanternModel {
    let injection = Injection {
        pupil_pixels: pixels,
        ..Injection::default()
    };
    let lantern = IdealLanternSpec::default().build(1.55, seed).unwrap();
    let nolls: Vec<usize> = (2..11).collect();
    LanternOptics::new(injection, &nolls, lantern.basis, lantern.propagation)
        .unwrap()
        .collapse()
        .unwrap()
}

/// The test system's pupil (hard-edged, as the ideal lantern's model pupil) and its 30-mode DM.
fn pupil_and_dm() -> (Pupil, ModalDm) {
    let telescope = TelescopeSpec {
        pupil_pixels: PUPIL,
        aperture_supersampling: 1,
        ..TelescopeSpec::default()
    };
    let pupil = Pupil::new(telescope).unwrap();
    let dm = ModalDm::new(&pupil, 30).unwrap();
    (pupil, dm)
}

fn system() -> AoSystem {
    system_normalising_flux(true)
}

fn system_normalising_flux(normalised: bool) -> AoSystem {
    let (pupil, dm) = pupil_and_dm();
    let pyramid = ModulatedPyramid::new(
        &pupil,
        PyramidSpec {
            focal_sampling: 2,
            ..PyramidSpec::default()
        },
    )
    .unwrap();
    let reconstructor =
        PyramidReconstructor::calibrate(&pupil, &dm, &pyramid, PyramidCalibrationSpec::default(), &|| ()).unwrap();
    let lantern = LanternWfs::new(ideal_lantern(PUPIL / 2), &pupil, &dm)
        .unwrap()
        .with_flux_normalisation(normalised);
    let ncpa = NcpaSpec::default().phase(&pupil).unwrap();
    AoSystem::new(pupil, dm, pyramid, reconstructor, lantern, ncpa).unwrap()
}

/// The linear reconstructor of `model` (probe 0.01 rad, singular values cut at 1e-3).
fn linear_of(model: &LanternModel) -> LinearReconstructor {
    LinearReconstructor::calibrate(model, 0.01, Regularisation::Cutoff { fraction: 1e-3 }).unwrap()
}

/// The linear reconstructor as `lantern loop` builds it: flux-matched push-pull of 0.01 rad,
/// singular values below 1e-3 of the largest cut.
fn loop_linear(model: &LanternModel) -> LinearReconstructor {
    let cutoff = Regularisation::Cutoff { fraction: 1e-3 };
    LinearReconstructor::calibrate_reading(model, 0.01, cutoff, PortFlux::Matched).unwrap()
}

/// The loop's gradient solve as `lantern loop` sets it: flux-matched and local (no extra starts,
/// no twin image), started from the linear reading.
fn loop_gradient_settings() -> lantern_model::gradient_retrieval::GradientSettings {
    lantern_model::gradient_retrieval::GradientSettings {
        flux: PortFlux::Matched,
        extra_starts: 0,
        twin_image: false,
        ..Default::default()
    }
}

/// A screen of `d_over_r0` at the sensing wavelength.
fn screen(system: &AoSystem, d_over_r0: f64) -> InfinitePhaseScreen {
    InfinitePhaseScreen::new(&screen_spec(system, d_over_r0), 7).unwrap()
}

/// The turbulence of `d_over_r0` given at the sensing wavelength, on `system`'s pupil.
fn screen_spec(system: &AoSystem, d_over_r0: f64) -> ScreenSpec {
    let turbulence = TurbulenceSpec {
        r0_wavelength_m: system.pupil.spec.wavelength_m,
        ..TurbulenceSpec::default()
    };
    turbulence.screen(&system.pupil.spec, d_over_r0).unwrap()
}

#[test]
fn the_lantern_corrects_the_ncpa_that_the_pyramid_cannot_see() {
    let system = system();
    let linear = linear_of(system.lantern.model());
    let control = ControlSpec {
        frames: 300,
        ..ControlSpec::default()
    };
    let single = system
        .run(screen(&system, 2.0), Configuration::Single, &control, &|| ())
        .unwrap();
    let multi = system
        .run(screen(&system, 2.0), Configuration::Multi(&linear), &control, &|| ())
        .unwrap();
    // Both DMs follow the same turbulence; the multi-WFS one adds the NCPA's focus, to the
    // fraction gain / (1 - leak + gain) where the leaky integrator settles.
    let settled = 0.3 * 0.3 / (1.0 - 0.999 + 0.3);
    let added = multi.final_commands[FOCUS] - single.final_commands[FOCUS];
    assert!(
        (added - settled).abs() < 0.03,
        "the lantern added {added} rad of focus for an NCPA of 0.3 rad"
    );
    let (s_single, s_multi) = (
        lantern_loop::eventual_strehl(&single.strehl),
        lantern_loop::eventual_strehl(&multi.strehl),
    );
    // Removing 0.3 rad of focus gains about exp(0.09) in Strehl.
    assert!(s_multi > 1.05 * s_single, "Strehl multi {s_multi} vs single {s_single}");
    assert_eq!(multi.lantern_frames, 200);
    assert_eq!(single.lantern_frames, 0);
}

/// Where the loop is linear the perturbed start fades: 1e-6 rad of tip moves the first frames'
/// Strehl by about 3e-7 and, 150 frames on, by at most a tenth of that (the well-sensed modes damp
/// it at the loop's gain, the poorly sensed ones only at its leak). Beyond the pyramid's range the
/// two runs part instead, by a few hundredths of Strehl (docs/closed-loop.md).
#[test]
fn the_perturbed_pyramid_alone_fades_in_weak_turbulence() {
    let system = system();
    let control = |initial_tip_rad| ControlSpec {
        frames: 200,
        initial_tip_rad,
        ..ControlSpec::default()
    };
    let run = |tip| {
        system
            .run(screen(&system, 2.0), Configuration::Single, &control(tip), &|| ())
            .unwrap()
    };
    let (single, perturbed) = (run(0.0), run(1e-6));
    let largest = |range: std::ops::Range<usize>| {
        single.strehl[range.clone()]
            .iter()
            .zip(&perturbed.strehl[range])
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max)
    };
    let (first, last) = (largest(0..10), largest(150..200));
    assert!(first > 1e-8 && first < 1e-5, "the first frames differ by {first}");
    assert!(
        last < first / 10.0,
        "the runs differ by {last} after 150 frames, {first} at first"
    );
}

#[test]
fn the_same_seed_gives_the_same_run() {
    let system = system();
    let control = ControlSpec {
        frames: 40,
        ..ControlSpec::default()
    };
    let a = system
        .run(screen(&system, 16.0), Configuration::Single, &control, &|| ())
        .unwrap();
    let b = system
        .run(screen(&system, 16.0), Configuration::Single, &control, &|| ())
        .unwrap();
    assert_eq!(a.strehl, b.strehl);
    assert!(a.strehl.iter().all(|s| (0.0..=1.0).contains(s)));
    // The loop closes: the last frames beat the open-loop first one.
    assert!(
        lantern_loop::eventual_strehl(&a.strehl) > a.strehl[0],
        "{:?}",
        &a.strehl[..5]
    );
}

#[test]
fn a_reconstructor_of_another_lantern_is_refused() {
    let system = system();
    let other = ideal_lantern(PUPIL / 2);
    let three_modes = other.with_first_modes(3).unwrap();
    let linear = linear_of(&three_modes);
    let control = ControlSpec {
        frames: 5,
        ..ControlSpec::default()
    };
    let error = system
        .run(screen(&system, 8.0), Configuration::Multi(&linear), &control, &|| ())
        .unwrap_err()
        .to_string();
    assert!(error.contains("3 modes") && error.contains("9 modes"), "{error}");
}

#[test]
fn photon_noise_on_the_lantern_is_poisson_about_the_noise_free_intensities() {
    let (pupil, dm) = pupil_and_dm();
    let clean = LanternWfs::new(ideal_lantern(PUPIL / 2), &pupil, &dm).unwrap();
    let photons = 2e4;
    let noisy = clean.clone().with_photon_noise(photons, 5).unwrap();
    assert!(clean.clone().with_photon_noise(0.0, 5).is_err());
    let field: Vec<num_complex::Complex64> = pupil.amplitude.iter().map(|&a| a.into()).collect();
    let truth = clean.measure(&field, clean.noise_generator().as_mut());
    assert_eq!(truth, clean.intensities(&field), "no noise unless asked");
    let mut rng = noisy.noise_generator();
    let draws = 4000;
    let (mut mean, mut var) = (vec![0.0; truth.len()], vec![0.0; truth.len()]);
    for _ in 0..draws {
        let y = noisy.measure(&field, rng.as_mut());
        for k in 0..y.len() {
            mean[k] += y[k] / draws as f64;
            var[k] += (y[k] - truth[k]).powi(2) / draws as f64;
        }
    }
    for k in 0..truth.len() {
        // Poisson: mean y, variance y / photons; 4000 draws know the variance to about 2.2 %.
        let sigma = (truth[k] / photons).sqrt();
        assert!(
            (mean[k] - truth[k]).abs() < 5.0 * sigma / (draws as f64).sqrt(),
            "port {k}"
        );
        assert!(
            (var[k] / (sigma * sigma) - 1.0).abs() < 0.12,
            "port {k}: {}",
            var[k] / (sigma * sigma)
        );
    }
}

/// A reconstructor calibrated on another lantern (another unitary, same shape) reads garbage: the
/// lantern model at its estimates misses the measured intensities, and the misfit guard (the
/// default) ignores the lantern on every frame, so the loop is the single-WFS one.
/// One run of `config` under `control` through the test screen at `d_over_r0`.
/// `control` with the range, misfit and flux guards off.
fn without_guards(control: ControlSpec) -> ControlSpec {
    ControlSpec {
        lantern_range_rad: f64::INFINITY,
        lantern_misfit_max: f64::INFINITY,
        lantern_flux_drop_max: f64::INFINITY,
        ..control
    }
}

fn run_at(system: &AoSystem, d_over_r0: f64, config: Configuration, control: &ControlSpec) -> LoopRun {
    system.run(screen(system, d_over_r0), config, control, &|| ()).unwrap()
}

/// A guarded run that set the lantern aside on every frame ends where the pyramid alone does.
fn assert_is_the_pyramid_alone(guarded: &LoopRun, single: &LoopRun) {
    let (a, b) = (
        lantern_loop::eventual_strehl(&guarded.strehl),
        lantern_loop::eventual_strehl(&single.strehl),
    );
    assert!((a - b).abs() < 1e-9, "guarded {a} vs single {b}");
}

#[test]
fn the_misfit_guard_ignores_a_lantern_that_its_model_does_not_explain() {
    let system = system();
    let wrong = linear_of(&ideal_lantern_of_seed(PUPIL / 2, 2));
    let guarded = ControlSpec {
        frames: 150,
        ..ControlSpec::default()
    };
    let unguarded = without_guards(guarded);
    let run = |config, control: &ControlSpec| run_at(&system, 2.0, config, control);
    let single = run(Configuration::Single, &guarded);
    let blind = run(Configuration::Multi(&wrong), &unguarded);
    assert_eq!(blind.lantern_frames, 50);
    assert!(
        blind.mean_lantern_misfit > guarded.lantern_misfit_max,
        "misfit {}",
        blind.mean_lantern_misfit
    );
    let safe = run(Configuration::Multi(&wrong), &guarded);
    assert_eq!(safe.lantern_frames, 0);
    // The guard says so: it set the lantern aside on each of the 50 frames of the lantern loop.
    assert_eq!(safe.guard_frames.misfit, 50);
    assert_eq!(blind.guard_frames, lantern_loop::GuardFrames::default());
    assert_is_the_pyramid_alone(&safe, &single);
}

/// A reconstructor that reads `tip_rad` too much tip (Noll 2) on every frame.
struct TippedReading<'a> {
    inner: &'a dyn Reconstructor,
    tip_rad: f64,
}

impl Reconstructor for TippedReading<'_> {
    fn name(&self) -> &str {
        "tipped"
    }
    fn n_ports(&self) -> usize {
        self.inner.n_ports()
    }
    fn n_modes(&self) -> usize {
        self.inner.n_modes()
    }
    fn reconstruct_checked(&self, intensities: &[f64]) -> Vec<f64> {
        let mut c = self.inner.reconstruct_checked(intensities);
        c[0] += self.tip_rad;
        c
    }
}

/// The range guard alone (the misfit and flux guards off): a reading 2 rad off in tip disagrees
/// with the pyramid by 2/3 rad RMS over the 9 sensed modes, beyond the 0.6 rad range, so every
/// frame of the lantern loop sets it aside and the loop is the pyramid's; without the guard the
/// tip is written onto the DM; a reading 0.3 rad off passes on every frame.
#[test]
fn the_range_guard_sets_aside_a_reading_far_from_the_pyramids() {
    let system = system();
    let linear = linear_of(system.lantern.model());
    let tipped = TippedReading {
        inner: &linear,
        tip_rad: 2.0,
    };
    let guarded = ControlSpec {
        frames: 150,
        lantern_misfit_max: f64::INFINITY,
        lantern_flux_drop_max: f64::INFINITY,
        ..ControlSpec::default()
    };
    assert!((guarded.lantern_range_rad - 0.6).abs() < 1e-12);
    let unguarded = ControlSpec {
        lantern_range_rad: f64::INFINITY,
        ..guarded
    };
    let run = |config, control: &ControlSpec| run_at(&system, 2.0, config, control);
    let single = run(Configuration::Single, &guarded);
    let safe = run(Configuration::Multi(&tipped), &guarded);
    assert_eq!(safe.lantern_frames, 0);
    assert_eq!(safe.guard_frames.range, 50);
    assert_eq!(safe.guard_frames.misfit + safe.guard_frames.flux, 0);
    assert_is_the_pyramid_alone(&safe, &single);
    let blind = run(Configuration::Multi(&tipped), &unguarded);
    assert_eq!(blind.lantern_frames, 50);
    assert_eq!(blind.guard_frames, lantern_loop::GuardFrames::default());
    let (c, b) = (
        lantern_loop::eventual_strehl(&blind.strehl),
        lantern_loop::eventual_strehl(&single.strehl),
    );
    assert!(c < b - 0.05, "the tipped reading should cost the loop: {c} against {b}");
    // Within its range the guard passes a reading: 0.3 rad of tip is 0.1 rad RMS, and the DM
    // holds 0.33 rad of tip at frame 150. A biased reading does not stay in range for long: the
    // tip the loop writes takes the linear reconstructor beyond its range and the loop runs away
    // (6.6 rad of tip at frame 600 without the pyramid's reference, 1.3 with it). With 0.5 rad
    // the DM already holds 1.6 rad of tip at frame 150, with or without the reference, and the
    // guard catches the disagreement on 2 of those frames with it, none without.
    let within = TippedReading {
        inner: &linear,
        tip_rad: 0.3,
    };
    let passed = run(Configuration::Multi(&within), &guarded);
    assert_eq!(passed.guard_frames.range, 0);
    assert_eq!(passed.lantern_frames, 50);
}

/// Light that the residual's high orders scatter beyond the lantern's guided modes lowers every
/// port alike (a phase grating of amplitude `a` keeps `J0(a)^2` of the flux in the zeroth order).
/// The model's sensed modes make no such drop, so the raw intensities read as a low-order
/// aberration; scaled to the model's flux the reading is the grating-free one.
#[test]
fn flux_normalisation_removes_the_bias_of_light_scattered_out_of_the_lantern() {
    let (pupil, dm) = pupil_and_dm();
    let normalised = LanternWfs::new(ideal_lantern(PUPIL / 2), &pupil, &dm).unwrap();
    let raw = normalised.clone().with_flux_normalisation(false);
    let linear = linear_of(normalised.model());
    let mut commands = vec![0.0; dm.n_modes()];
    commands[FOCUS] = 0.1;
    let mut focus = vec![0.0; PUPIL * PUPIL];
    dm.phase_into(&commands, &mut focus);
    // 8 cycles across the pupil: the grating's first orders land 8 lambda/D off axis, beyond the core.
    let amplitude = 0.6;
    let grated: Vec<f64> = focus
        .iter()
        .enumerate()
        .map(|(i, f)| f + amplitude * (2.0 * std::f64::consts::PI * 8.0 * (i % PUPIL) as f64 / PUPIL as f64).cos())
        .collect();
    let ports = |phase: &[f64]| {
        let mut field = vec![num_complex::Complex64::default(); PUPIL * PUPIL];
        pupil.field_into(phase, &mut field);
        normalised.intensities(&field)
    };
    let (clean, scattered) = (ports(&focus), ports(&grated));
    let kept = scattered.iter().sum::<f64>() / clean.iter().sum::<f64>();
    let j0 = 0.9120048634972191; // J0(0.6)
    assert!((kept - j0 * j0).abs() < 0.03, "flux kept {kept}, J0^2 = {}", j0 * j0);
    let read = |wfs: &LanternWfs, y: &[f64]| wfs.to_dm(&linear.reconstruct(&wfs.signal(y)).unwrap());
    let sensed = normalised.sensed_dm_modes();
    let rms_gap = |a: &[f64], b: &[f64]| {
        (sensed.iter().map(|&j| (a[j] - b[j]).powi(2)).sum::<f64>() / sensed.len() as f64).sqrt()
    };
    let truth = read(&normalised, &clean);
    assert!((truth[FOCUS] - 0.1).abs() < 0.01, "focus read {}", truth[FOCUS]);
    let (gap_normalised, gap_raw) = (
        rms_gap(&read(&normalised, &scattered), &truth),
        rms_gap(&read(&raw, &scattered), &read(&raw, &clean)),
    );
    assert!(
        gap_normalised < 0.01,
        "normalised reading moved {gap_normalised} rad RMS"
    );
    assert!(gap_raw > 0.03, "raw reading moved only {gap_raw} rad RMS");
}

/// Runs the pyramid alone, and the linear lantern loop reading normalised and raw ports, on the
/// same turbulence of `d_over_r0` at the sensing wavelength; their eventual Strehls, the raw
/// loop's trusted frames and the frame at which the flux guard stopped the normalised one.
fn single_normalised_raw(d_over_r0: f64, frames: usize) -> ([f64; 3], usize, Option<usize>) {
    let (normalised, raw) = (system(), system_normalising_flux(false));
    let linear = linear_of(normalised.lantern.model());
    let control = ControlSpec {
        frames,
        ..ControlSpec::default()
    };
    let run = |system: &AoSystem, config| system.run(screen(system, d_over_r0), config, &control, &|| ()).unwrap();
    let single = run(&normalised, Configuration::Single);
    let multi = run(&normalised, Configuration::Multi(&linear));
    let unnormalised = run(&raw, Configuration::Multi(&linear));
    let eventual = lantern_loop::eventual_strehl;
    (
        [
            eventual(&single.strehl),
            eventual(&multi.strehl),
            eventual(&unnormalised.strehl),
        ],
        unnormalised.lantern_frames,
        multi.lantern_tripped_at,
    )
}

/// At D/r0 = 4 the 30-mode DM leaves a halo that lowers all the lantern's ports: read raw,
/// the lantern passes the guards on half its frames or more, yet writes the flux drop onto the DM
/// as low-order aberration and loses to the pyramid alone (0.794 against 0.804; 0.703 without the
/// pyramid's reference, which keeps the integrator from writing the pyramid's cross-talk of that
/// aberration onto the DM's other modes as well); normalised, it corrects the NCPA.
#[test]
fn the_normalised_lantern_corrects_the_ncpa_where_the_raw_one_loses_to_the_pyramid() {
    let ([single, normalised, raw], raw_trusted, tripped) = single_normalised_raw(4.0, 500);
    assert_eq!(tripped, None);
    assert!(raw_trusted > 150, "the raw lantern was trusted on {raw_trusted} frames");
    assert!(raw < single - 0.005, "raw {raw} vs single {single}");
    assert!(normalised > single + 0.02, "normalised {normalised} vs single {single}");
}

/// The limit of the normalisation (docs/closed-loop.md): on this 30-mode DM the uncorrected
/// halo from D/r0 = 6 on falls at the lantern core's edge, unevenly over the ports, and the
/// normalised lantern loses to the pyramid alone until the flux guard stops it. Prints the table;
/// asserts only that the normalisation still helps at D/r0 = 4.
#[test]
#[ignore]
fn low_order_dm_halo_table() {
    let system = system();
    let linear = linear_of(system.lantern.model());
    let no_flux_guard = ControlSpec {
        frames: 500,
        lantern_flux_drop_max: f64::INFINITY,
        ..ControlSpec::default()
    };
    for d_over_r0 in [4.0, 6.0, 8.0, 12.0, 16.0] {
        let ([single, normalised, raw], raw_trusted, tripped) = single_normalised_raw(d_over_r0, 500);
        let unguarded = run_at(&system, d_over_r0, Configuration::Multi(&linear), &no_flux_guard);
        let unguarded = lantern_loop::eventual_strehl(&unguarded.strehl);
        eprintln!(
            "D/r0 = {d_over_r0}: single {single:.3}, normalised {normalised:.3} (flux guard tripped at {tripped:?}; \
             {unguarded:.3} without it), raw {raw:.3} (trusted on {raw_trusted} frames)"
        );
        if d_over_r0 == 4.0 {
            assert!(normalised > single && normalised > raw);
        }
    }
}

/// The goal's first rule on this 30-mode system, D/r0 = 4 to 12 at the sensing wavelength: each
/// lantern loop (the flux-matched linear reconstructor and the local gradient solve from it, as
/// `lantern loop` runs them; noise free, the shipped guards, 1000 frames) ends at or above the
/// pyramid alone minus 0.005, judged as `lantern loop`'s matrix judges a cell: its mean
/// difference over seeds 1 to 5 is not below -0.005 by more than two standard errors; and at most
/// 5 % of the cells (configuration, D/r0) hold a run in which the flux guard tripped. Prints each
/// cell's mean, its standard error, its worst run, and the runs in which the flux guard tripped
/// and in which any guard acted (docs/closed-loop.md, "Where the normalisation stops helping").
/// It fails today on the trips: no cell loses, because the flux guard sets the lantern aside.
/// Printed as well: the same without the flux guard, and with a 0.3 Hz lantern path with and
/// without it (docs/closed-loop.md). 222 s on 2 cores of an AMD EPYC (`cargo test --release -p lantern-loop --test closed_loop
/// the_lantern_loops_hold_the_30_mode_pyramid -- --ignored --nocapture`).
#[test]
#[ignore]
fn the_lantern_loops_hold_the_30_mode_pyramid_alone_from_d_over_r0_4_to_12() {
    use lantern_model::gradient_retrieval::GradientRetrieval;
    let system = system();
    let model = system.lantern.model().clone();
    let linear = loop_linear(&model);
    let gradient = GradientRetrieval::new(&model, loop_gradient_settings(), Some(&linear));
    let shipped = ControlSpec::default();
    let unlatched = ControlSpec {
        lantern_flux_drop_max: f64::INFINITY,
        ..shipped
    };
    let controls = [
        ("shipped", shipped),
        ("no flux guard", unlatched),
        (
            "0.3 Hz",
            ControlSpec {
                cutoff_hz: 0.3,
                ..shipped
            },
        ),
        (
            "0.3 Hz, no flux guard",
            ControlSpec {
                cutoff_hz: 0.3,
                ..unlatched
            },
        ),
    ];
    let (mut losing, mut tripped_cells, mut cells) = (Vec::new(), Vec::new(), 0usize);
    for d_over_r0 in [4.0, 6.0, 8.0, 10.0, 12.0] {
        let spec = screen_spec(&system, d_over_r0);
        let run = |seed: u64, config, control: &ControlSpec| {
            let run = system
                .run(InfinitePhaseScreen::new(&spec, seed).unwrap(), config, control, &|| ())
                .unwrap();
            (
                lantern_loop::eventual_strehl(&run.strehl),
                run.lantern_tripped_at.is_some(),
                run.guard_frames.any(),
            )
        };
        // The pyramid alone does not read the lantern path's settings.
        let single: Vec<f64> = (1..=5)
            .map(|seed| run(seed, Configuration::Single, &shipped).0)
            .collect();
        for (label, control) in &controls {
            for (name, reconstructor) in [("linear", &linear as &dyn Reconstructor), ("gradient", &gradient)] {
                let runs: Vec<(f64, bool, bool)> = (1..=5u64)
                    .map(|seed| run(seed, Configuration::Multi(reconstructor), control))
                    .collect();
                let differences: Vec<f64> = runs.iter().zip(&single).map(|((s, ..), p)| s - p).collect();
                let mean = differences.iter().sum::<f64>() / 5.0;
                let error = (differences.iter().map(|d| (d - mean).powi(2)).sum::<f64>() / 4.0 / 5.0).sqrt();
                let worst = differences.iter().copied().fold(f64::INFINITY, f64::min);
                let tripped = runs.iter().filter(|(_, t, _)| *t).count();
                let guarded = runs.iter().filter(|(.., g)| *g).count();
                println!(
                    "{label}, D/r0 {d_over_r0}: pyramid alone {:.3}; {name} {mean:+.3} ({error:.3}), worst {worst:+.3}, the flux guard tripping in {tripped} of 5 runs, a guard (any) acting in {guarded}",
                    single.iter().sum::<f64>() / 5.0
                );
                if *label != "shipped" {
                    continue;
                }
                cells += 1;
                if tripped > 0 {
                    tripped_cells.push(format!("{name} at D/r0 {d_over_r0}"));
                }
                if mean + 2.0 * error < -0.005 {
                    losing.push(format!("{name} at D/r0 {d_over_r0}: {mean:+.3} ({error:.3})"));
                }
            }
        }
    }
    // 5 % of the 10 cells: none may trip.
    assert!(
        losing.is_empty() && tripped_cells.len() as f64 <= 0.05 * cells as f64,
        "cells losing: {losing:?}; {} of {cells} cells with a flux-guard trip: {tripped_cells:?}",
        tripped_cells.len()
    );
}

/// Where a halo on the lantern's core biases even its normalised reading (the 30-mode DM at
/// D/r0 = 12), the lantern path lowers the flux the lantern couples; the flux guard stops it
/// before the eventual window and the loop ends as the pyramid's.
#[test]
fn the_flux_guard_stops_a_lantern_that_lowers_its_coupled_flux() {
    let system = system();
    let linear = linear_of(system.lantern.model());
    let guarded = ControlSpec {
        frames: 500,
        ..ControlSpec::default()
    };
    let unguarded = ControlSpec {
        lantern_flux_drop_max: f64::INFINITY,
        ..guarded
    };
    let run = |config, control: &ControlSpec| run_at(&system, 12.0, config, control);
    let eventual = |r: &LoopRun| lantern_loop::eventual_strehl(&r.strehl);
    let single = run(Configuration::Single, &guarded);
    let free = run(Configuration::Multi(&linear), &unguarded);
    let stopped = run(Configuration::Multi(&linear), &guarded);
    assert_eq!(free.lantern_tripped_at, None);
    assert!(
        eventual(&free) < eventual(&single) - 0.05,
        "unguarded {} vs single {}",
        eventual(&free),
        eventual(&single)
    );
    let trip = stopped.lantern_tripped_at.expect("the flux guard trips");
    assert!(trip < 300, "tripped at frame {trip}, inside the eventual window");
    assert_eq!(
        stopped.guard_frames.flux,
        stopped.strehl.len() - trip,
        "from its trip to the end"
    );
    assert_eq!(free.guard_frames.flux, 0);
    assert!(
        (eventual(&stopped) - eventual(&single)).abs() < 0.01,
        "guarded {} vs single {}",
        eventual(&stopped),
        eventual(&single)
    );
}

/// Photon noise on the ports: the residual a least-squares fit of the sensed modes leaves
/// (flux-matched when `normalised`, as the loop fits normalised ports) has the energy the misfit
/// guard expects of it ([`LanternWfs::noise_residual`]), the mean over 400 noisy frames within
/// three standard errors; subtracting all of the noise, as if nothing were fitted, expects about
/// twice as much. A frame without light has an infinite misfit.
fn misfit_guard_expects_the_noise_a_fit_leaves(normalised: bool) {
    use lantern_model::port_flux::match_jacobian_to_flux;
    use rand::SeedableRng;
    use rand_distr::{Distribution, Poisson, StandardNormal};
    let (pupil, dm) = pupil_and_dm();
    let photons = 1e4;
    let wfs = LanternWfs::new(ideal_lantern(PUPIL / 2), &pupil, &dm)
        .unwrap()
        .with_flux_normalisation(normalised)
        .with_photon_noise(photons, 3)
        .unwrap();
    let model = wfs.model().clone();
    let m = model.n_modes();
    let mut rng = rand::rngs::StdRng::seed_from_u64(9);
    let frames = 400;
    let (mut gaps, mut expected, mut all_noise) = (Vec::new(), 0.0, 0.0);
    for _ in 0..frames {
        let c: Vec<f64> = (0..m)
            .map(|_| {
                let v: f64 = StandardNormal.sample(&mut rng);
                0.1 * v
            })
            .collect();
        let y: Vec<f64> = model
            .intensities(&c)
            .iter()
            .map(|v| Poisson::new(photons * v.max(1e-12)).unwrap().sample(&mut rng) / photons)
            .collect();
        let fit = wfs.fit_from(&c, &y);
        let (mut modelled, mut j) = model.jacobian(&fit);
        if normalised {
            match_jacobian_to_flux(&mut modelled, &mut j, m, y.iter().sum());
        }
        let gap = modelled.iter().zip(&y).map(|(a, b)| (a - b).powi(2)).sum::<f64>();
        let noise = wfs.noise_residual(&modelled, &j, photons);
        // The guard's misfit is this gap beyond this noise, relative to the ports.
        let norm: f64 = y.iter().map(|v| v * v).sum();
        let misfit = ((gap - noise).max(0.0) / norm).sqrt();
        assert!(
            (wfs.misfit(&fit, &y) - misfit).abs() < 1e-12,
            "{} vs {misfit}",
            wfs.misfit(&fit, &y)
        );
        gaps.push(gap);
        expected += noise / f64::from(frames);
        all_noise += modelled.iter().sum::<f64>() / photons / f64::from(frames);
    }
    let mean = gaps.iter().sum::<f64>() / f64::from(frames);
    let spread = (gaps.iter().map(|g| (g - mean).powi(2)).sum::<f64>() / f64::from(frames - 1)).sqrt();
    let standard_error = spread / f64::from(frames).sqrt();
    assert!(
        (mean - expected).abs() < 3.0 * standard_error,
        "residual energy {mean:e} +- {standard_error:e}, expected {expected:e}"
    );
    assert!(all_noise - mean > 10.0 * standard_error, "{all_noise:e} vs {mean:e}");
    assert_eq!(wfs.misfit(&vec![0.0; m], &vec![0.0; model.n_ports()]), f64::INFINITY);
}

#[test]
fn the_misfit_guard_expects_the_noise_a_flux_matched_fit_leaves() {
    misfit_guard_expects_the_noise_a_fit_leaves(true);
}

#[test]
fn the_misfit_guard_expects_the_noise_an_absolute_fit_leaves() {
    misfit_guard_expects_the_noise_a_fit_leaves(false);
}

/// The misfit guard's exception, branch by branch ([`LanternWfs::reading_stands`]), on the
/// noise-free test lantern at 0.3 rad of mixed modes `c`: a reading at `c` stands; a reading
/// 0.4 rad away, which the model at it misses, stands when the fit started from it (back at `c`)
/// is within range of it and the pyramid reads farther from that fit, and is set aside when the
/// range is shorter than that distance or the pyramid reads nearer the fit; ports of another
/// lantern, which only a fit far beyond the range explains, are set aside.
#[test]
fn the_misfit_guard_sets_aside_a_reading_that_no_nearby_fit_explains() {
    let (pupil, dm) = pupil_and_dm();
    let model = ideal_lantern(PUPIL / 2);
    let wfs = LanternWfs::new(model.clone(), &pupil, &dm).unwrap();
    let m = model.n_modes();
    let unit = |phase: f64| -> Vec<f64> {
        let v: Vec<f64> = (0..m).map(|k| ((k as f64 + 1.0) * phase).sin()).collect();
        let norm = (v.iter().map(|x| x * x).sum::<f64>() / m as f64).sqrt();
        v.iter().map(|x| x / norm).collect()
    };
    let c: Vec<f64> = unit(1.3).iter().map(|v| 0.3 * v).collect();
    let offset: Vec<f64> = unit(2.9).iter().map(|v| 0.4 * v).collect();
    let estimate: Vec<f64> = c.iter().zip(&offset).map(|(a, b)| a + b).collect();
    let beyond: Vec<f64> = c.iter().zip(&offset).map(|(a, b)| a - 2.0 * b).collect();
    let sensed = wfs.sensed_dm_modes();
    let on_sensed = |coefficients: &[f64]| -> Vec<f64> {
        let dm = wfs.to_dm(coefficients);
        sensed.iter().map(|&j| dm[j]).collect()
    };
    let rms =
        |a: &[f64], b: &[f64]| (a.iter().zip(b).map(|(x, y)| (x - y).powi(2)).sum::<f64>() / a.len() as f64).sqrt();
    let distance = rms(&on_sensed(&estimate), &on_sensed(&c));
    let y = model.intensities(&c);
    let (max, range) = (0.25, 0.6);
    let stands = |estimate: &[f64], pyramid: &[f64], range: f64, y: &[f64]| {
        wfs.reading_stands(estimate, wfs.misfit(estimate, y), y, pyramid, max, range)
    };
    assert!(wfs.misfit(&c, &y) < 1e-9);
    assert!(stands(&c, &on_sensed(&vec![0.0; m]), range, &y));
    // The reading 0.4 rad off: the model at it misses the ports, a fit from it finds `c`.
    assert!(wfs.misfit(&estimate, &y) > max, "misfit {}", wfs.misfit(&estimate, &y));
    let fit = wfs.fit_from(&estimate, &y);
    assert!(rms(&on_sensed(&fit), &on_sensed(&c)) < 1e-6, "{fit:?} vs {c:?}");
    assert!(distance > 0.3 && distance < range, "{distance}");
    assert!(stands(&estimate, &on_sensed(&beyond), range, &y));
    assert!(!stands(&estimate, &on_sensed(&beyond), 0.9 * distance, &y));
    assert!(!stands(&estimate, &on_sensed(&c), range, &y));
    // Another lantern's ports: the model misses them at the reading, and the fit that explains
    // them lies far beyond the lantern's range of it.
    let other = ideal_lantern_of_seed(PUPIL / 2, 2).intensities(&c);
    assert!(wfs.misfit(&c, &other) > max, "misfit {}", wfs.misfit(&c, &other));
    let refit = wfs.fit_from(&c, &other);
    assert!(rms(&on_sensed(&refit), &on_sensed(&c)) > range, "{refit:?}");
    assert!(!stands(&c, &on_sensed(&vec![0.0; m]), range, &other));
    // With no range limit and the pyramid far off, the fit's own misfit decides: set aside under
    // a bound below it, standing under one just above it.
    let refit_misfit = wfs.misfit(&refit, &other);
    let far: Vec<f64> = on_sensed(&refit).iter().map(|v| v + 10.0).collect();
    let reading_misfit = wfs.misfit(&c, &other);
    assert!(
        reading_misfit > 1.01 * refit_misfit,
        "{reading_misfit} vs {refit_misfit}"
    );
    assert!(!wfs.reading_stands(&c, reading_misfit, &other, &far, 0.99 * refit_misfit, f64::INFINITY));
    assert!(wfs.reading_stands(&c, reading_misfit, &other, &far, 1.01 * refit_misfit, f64::INFINITY));
}

/// No guard caps the NCPA the lantern can correct: with 0.8 rad of focus NCPA (beyond the linear
/// reconstructor's linear range, where the model at its reading misses the ports) at D/r0 = 2 at
/// the sensing wavelength, the linear and gradient loops (flux-matched, as `lantern loop` runs
/// them) write all but at most 0.08 rad of it onto the DM over 1000 frames (the focus the
/// multi-WFS DM holds at the end beyond the pyramid alone's), no guard setting a frame aside.
#[test]
fn the_lantern_corrects_a_large_ncpa_beyond_its_linear_range() {
    use lantern_model::gradient_retrieval::GradientRetrieval;
    let mut system = system();
    let ncpa_rad = 0.8;
    system.ncpa = NcpaSpec {
        nolls: vec![4],
        rad: vec![ncpa_rad],
    }
    .phase(&system.pupil)
    .unwrap();
    let model = system.lantern.model().clone();
    let linear = loop_linear(&model);
    let gradient = GradientRetrieval::new(&model, loop_gradient_settings(), Some(&linear));
    let control = ControlSpec::default();
    let run = |config| system.run(screen(&system, 2.0), config, &control, &|| ()).unwrap();
    let single = run(Configuration::Single);
    let left: Vec<(&str, f64, lantern_loop::GuardFrames)> =
        [("linear", &linear as &dyn Reconstructor), ("gradient", &gradient)]
            .into_iter()
            .map(|(name, reconstructor)| {
                let multi = run(Configuration::Multi(reconstructor));
                let left = ncpa_rad - (multi.final_commands[FOCUS] - single.final_commands[FOCUS]);
                (name, left, multi.guard_frames)
            })
            .collect();
    for (name, rad, guards) in &left {
        assert!(
            rad.abs() <= 0.08,
            "{name}: {rad} rad of the NCPA left, guards {guards:?}; all: {left:?}"
        );
        assert!(!guards.any(), "{name}: a guard acted: {left:?}");
    }
}

/// The paper's loop pupil is supersampled, grey at the rim, while a lantern model's pupil is
/// hard-edged (`lantern model build`): the flat wavefront then reads as a small aberration of the
/// model, a static bias the lantern loop writes onto the DM. On the paper's 60-pixel pupil and the
/// ideal lantern: the flux-normalised ports differ from the model's flat ports by 4.9e-3 relative,
/// and the loop's gradient solver reads 1.6e-3 rad RMS from them (measured; asserted below 1e-2).
#[test]
fn the_grey_pupil_rim_biases_the_lantern_by_little() {
    use lantern_model::gradient_retrieval::GradientRetrieval;
    let pupil = Pupil::new(TelescopeSpec::default()).unwrap();
    assert_eq!((pupil.pixels(), pupil.spec.aperture_supersampling), (60, 6));
    let dm = ModalDm::new(&pupil, 30).unwrap();
    let model = ideal_lantern(60);
    let wfs = LanternWfs::new(model.clone(), &pupil, &dm).unwrap();
    let mut field = vec![num_complex::Complex64::default(); pupil.amplitude.len()];
    pupil.field_into(&vec![0.0; pupil.amplitude.len()], &mut field);
    let signal = wfs.signal(&wfs.intensities(&field));
    let m = model.n_modes();
    let flat = model.intensities(&vec![0.0; m]);
    let norm = |v: &[f64]| v.iter().map(|x| x * x).sum::<f64>().sqrt();
    let gap: Vec<f64> = signal.iter().zip(&flat).map(|(a, b)| a - b).collect();
    let relative = norm(&gap) / norm(&flat);
    let reading = GradientRetrieval::new(&model, loop_gradient_settings(), None)
        .solve_from(&vec![0.0; m], &signal, &vec![1.0; signal.len()])
        .0;
    let rms = (reading.iter().map(|c| c * c).sum::<f64>() / m as f64).sqrt();
    println!("grey rim: ports {relative:.2e} relative, gradient reading {rms:.2e} rad RMS");
    assert!(relative > 1e-5, "the rim changes the ports: {relative:e}");
    assert!(relative < 1e-2 && rms < 1e-2, "ports {relative:e}, reading {rms:e} rad");
}

/// The truth lantern (`LanternWfs::with_truth`) makes the ports while the model reconstructs
/// them: with the model itself as the truth the ports are the same to rounding and the loop the
/// same run; with another lantern as the truth (another unitary) the model misses its ports and the
/// misfit guard sets the lantern aside on every frame of the lantern loop. A truth of another
/// pupil is refused.
#[test]
fn the_truth_lantern_makes_the_ports_the_model_reads() {
    let (pupil, dm) = pupil_and_dm();
    let model = ideal_lantern(PUPIL / 2);
    let other = ideal_lantern_of_seed(PUPIL / 2, 2);
    let wfs = LanternWfs::new(model.clone(), &pupil, &dm).unwrap();
    let mut field = vec![num_complex::Complex64::default(); PUPIL * PUPIL];
    let phase: Vec<f64> = (0..PUPIL * PUPIL).map(|i| 0.3 * ((i as f64) * 0.01).sin()).collect();
    pupil.field_into(&phase, &mut field);
    let own = wfs.intensities(&field);
    let same = wfs.clone().with_truth(&model).unwrap().intensities(&field);
    let swapped = wfs.clone().with_truth(&other).unwrap().intensities(&field);
    let worst = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max);
    assert!(worst(&own, &same) < 1e-14, "{}", worst(&own, &same));
    assert!(worst(&own, &swapped) > 1e-3, "{}", worst(&own, &swapped));
    assert!(
        wfs.clone()
            .with_truth(&ideal_lantern(PUPIL / 4))
            .unwrap_err()
            .to_string()
            .contains("same ports and aperture")
    );

    let control = ControlSpec {
        frames: 150,
        ..ControlSpec::default()
    };
    let linear = linear_of(&model);
    let run = |system: &AoSystem| {
        system
            .run(screen(system, 2.0), Configuration::Multi(&linear), &control, &|| ())
            .unwrap()
    };
    let with_truth = |truth: &LanternModel| {
        let mut system = system();
        system.lantern = system.lantern.clone().with_truth(truth).unwrap();
        system
    };
    let honest = run(&system());
    let same_truth = run(&with_truth(&model));
    assert_eq!(honest.strehl, same_truth.strehl);
    assert_eq!(honest.lantern_frames, 50);
    let other_truth = run(&with_truth(&other));
    assert_eq!(other_truth.lantern_frames, 0, "{:?}", other_truth.guard_frames);
    assert_eq!(other_truth.guard_frames.misfit, 50);
}

/// The paper's system (60-pixel pupil, aperture supersampled 6 times, the 400-mode DM, the
/// pyramid with 30 camera pixels across each pupil image) behind the ideal lantern.
fn paper_system() -> AoSystem {
    paper_system_with_binning(PyramidSpec::default().detector_binning)
}

/// The paper's system with the pyramid's camera binning `binning` pupil pixels (2: the paper's
/// 30 camera pixels across a pupil image; 1: 60).
fn paper_system_with_binning(binning: usize) -> AoSystem {
    let pupil = Pupil::new(TelescopeSpec::default()).unwrap();
    let dm = ModalDm::new(&pupil, 400).unwrap();
    let spec = PyramidSpec {
        detector_binning: binning,
        ..PyramidSpec::default()
    };
    let pyramid = ModulatedPyramid::new(&pupil, spec).unwrap();
    let reconstructor =
        PyramidReconstructor::calibrate(&pupil, &dm, &pyramid, PyramidCalibrationSpec::default(), &|| ()).unwrap();
    let lantern = LanternWfs::new(ideal_lantern(60), &pupil, &dm).unwrap();
    let ncpa = NcpaSpec::default().phase(&pupil).unwrap();
    AoSystem::new(pupil, dm, pyramid, reconstructor, lantern, ncpa).unwrap()
}

/// On the paper's system the pyramid reads the DM's correction of the NCPA (0.3 rad of focus,
/// which it sees as a residual) with cross-talk into modes the lantern does not sense: not
/// linearity's `-o` alone. Without a reference for it the integrator writes that cross-talk onto
/// the DM, where the lantern reads the light it scatters as more focus, and the loop drifts: the
/// lantern loop keeps less than half of the Strehl that removing the NCPA gains (`exp(0.09) - 1`,
/// 0.094 of the pyramid alone's). With the reference refreshed every 10 frames it keeps most of it. Noise free, no
/// guard, D/r0 = 4 at the sensing wavelength.
#[test]
fn the_pyramids_reference_for_the_lanterns_offset_stops_the_drift_of_the_400_mode_dm() {
    let system = paper_system();
    // The pyramid's reading of the NCPA's correction alone, beyond -o.
    let mut offset = vec![0.0; system.lantern.sensed_dm_modes().len()];
    offset[FOCUS] = 0.3;
    let beyond_sensed = crosstalk_beyond_sensed(&system, &offset);
    assert!(
        beyond_sensed > 0.01,
        "cross-talk beyond the sensed modes {beyond_sensed} rad"
    );

    let linear = linear_of(system.lantern.model());
    let unguarded = without_guards(ControlSpec::default());
    assert_eq!(unguarded.pyramid_reference_frames, 10);
    let without = ControlSpec {
        pyramid_reference_frames: 0,
        ..unguarded
    };
    let eventual = |config: Configuration, control: &ControlSpec| {
        lantern_loop::eventual_strehl(&run_at(&system, 4.0, config, control).strehl)
    };
    let single = eventual(Configuration::Single, &unguarded);
    let gain = single * (0.09f64.exp() - 1.0);
    let (with_reference, without_reference) = (
        eventual(Configuration::Multi(&linear), &unguarded),
        eventual(Configuration::Multi(&linear), &without),
    );
    println!("single {single:.3}, linear {with_reference:.3} with the reference, {without_reference:.3} without");
    assert!(
        without_reference < single + 0.5 * gain,
        "without the reference: {without_reference} against single {single}"
    );
    assert!(
        with_reference > single + 0.75 * gain,
        "with the reference: {with_reference} against single {single}"
    );
}

/// The RMS over the modes the lantern does not sense of the pyramid's reading of the DM shape
/// `-offset` (the offset on the sensed modes).
fn crosstalk_beyond_sensed(system: &AoSystem, offset: &[f64]) -> f64 {
    let sensed = system.lantern.sensed_dm_modes();
    let mut reference = PyramidReference::new(1, system.dm.n_modes(), system.pupil.amplitude.len());
    let optics = (
        &system.pupil,
        &system.dm,
        &system.pyramid,
        &system.pyramid_reconstructor,
    );
    reference.refresh(optics, &sensed, offset);
    let c = reference.crosstalk();
    assert!(sensed.iter().all(|&j| c[j] == 0.0));
    c.iter().map(|c| c * c).sum::<f64>().sqrt()
}

/// The pyramid's cross-talk out of the sensed modes is not a linear calibration error: it
/// vanishes for a flat shape, and it grows as the square of the shape's amplitude (tip 0.25 and
/// 0.5 rad on the tests' system; a linear cross-talk would double).
#[test]
fn the_pyramids_crosstalk_beyond_the_sensed_modes_is_of_second_order() {
    let system = system();
    let tip = |a: f64| {
        let mut offset = vec![0.0; system.lantern.sensed_dm_modes().len()];
        offset[0] = a;
        offset
    };
    assert_eq!(crosstalk_beyond_sensed(&system, &tip(0.0)), 0.0);
    let (small, large) = (
        crosstalk_beyond_sensed(&system, &tip(0.25)),
        crosstalk_beyond_sensed(&system, &tip(0.5)),
    );
    println!("cross-talk beyond the sensed modes: {small:.4} rad for 0.25 rad of tip, {large:.4} for 0.5");
    let order = (large / small).log2();
    assert!((order - 2.0).abs() < 0.3, "cross-talk grows as amplitude^{order}");
}

/// No inverse crime in the reference: read through a model of the pyramid whose modulation is
/// off by `error` (a fraction of the paper's 5 lambda/D), the reference still stops the drift of
/// the test above: linear 0.953 and 0.948 for -10 % and +10 % (0.957 exact, 0.885 without a
/// reference), against the pyramid alone's 0.877.
#[test]
fn a_reference_through_an_inexact_pyramid_model_still_stops_the_drift() {
    let unguarded = without_guards(ControlSpec::default());
    // One system throughout: the pyramid alone has no reference, and each model replaces the last.
    let mut system = paper_system();
    let linear = linear_of(system.lantern.model());
    let single = lantern_loop::eventual_strehl(&run_at(&system, 4.0, Configuration::Single, &unguarded).strehl);
    let gain = single * (0.09f64.exp() - 1.0);
    for error in [-0.1, 0.1] {
        let spec = PyramidSpec {
            modulation_radius_lambda_over_d: 5.0 * (1.0 + error),
            ..PyramidSpec::default()
        };
        let model = ModulatedPyramid::new(&system.pupil, spec).unwrap();
        system = system.with_reference_pyramid(model).unwrap();
        let multi = run_at(&system, 4.0, Configuration::Multi(&linear), &unguarded);
        let strehl = lantern_loop::eventual_strehl(&multi.strehl);
        println!("modulation off by {error:+}: linear {strehl:.3} against single {single:.3}");
        assert!(
            strehl > single + 0.75 * gain,
            "modulation off by {error}: {strehl} against single {single}"
        );
    }
    // A model with other signals is refused.
    let finer = PyramidSpec {
        detector_binning: 1,
        ..PyramidSpec::default()
    };
    let finer = ModulatedPyramid::new(&system.pupil, finer).unwrap();
    assert!(system.with_reference_pyramid(finer).is_err());
}

/// The pyramid alone on the paper's system should hold a stationary Strehl once its loop has
/// converged, as it does behind a camera that resolves its DM; it does not. Its 400-mode DM piles
/// up shapes at the pupil's rim that the paper's 30 camera pixels across a pupil image do not
/// resolve (docs/closed-loop.md, "The pyramid alone drifts"). On the same screens (D/r0 = 8 at
/// the sensing wavelength, 3 seeds, the paper's 1000 frames and leak) the 60-pixel camera is the
/// control: it must hold, and the paper's system must hold as it does, within 0.02 of Strehl from
/// frames 100..200 to the last 400 (measured: the control 0.865 and 0.867 in means over the
/// seeds, the paper's system 0.812 and 0.737), converged to within 0.1 of the control's level.
/// The DM's shape at the end (mean phase inside 0.8 of the radius, RMS beyond 0.93, RMS per
/// radial order) is printed for both. This test asserts what should hold and fails today: 10 s
/// on 2 cores of an AMD EPYC (`cargo test --release -p lantern-loop --test closed_loop
/// the_pyramid_alone_holds -- --ignored --nocapture`).
#[test]
#[ignore]
fn the_pyramid_alone_holds_a_stationary_strehl_on_the_paper_system() {
    let mean = |s: &[f64]| s.iter().sum::<f64>() / s.len() as f64;
    // Mean Strehl over frames 100..200 and over the last 400, over seeds 1..3.
    let windows = |system: &AoSystem, label: &str| -> (f64, f64) {
        let spec = screen_spec(system, 8.0);
        let (mut early, mut late) = (0.0, 0.0);
        for seed in 1..=3 {
            let run = system
                .run(
                    InfinitePhaseScreen::new(&spec, seed).unwrap(),
                    Configuration::Single,
                    &ControlSpec::default(),
                    &|| (),
                )
                .unwrap();
            let mut order_power = std::collections::BTreeMap::<usize, (f64, usize)>::new();
            for (k, c) in run.final_commands.iter().enumerate() {
                let (n, _) = lantern_model::zernike::noll_to_nm(k + 2);
                let entry = order_power.entry(n).or_default();
                entry.0 += c * c;
                entry.1 += 1;
            }
            let mut phase = vec![0.0; system.pupil.amplitude.len()];
            system.dm.phase_into(&run.final_commands, &mut phase);
            let n = system.pupil.spec.pupil_pixels;
            let (mut inner, mut rim) = (Vec::new(), Vec::new());
            for (p, (&v, &a)) in phase.iter().zip(&system.pupil.amplitude).enumerate() {
                let centre = 0.5 * n as f64;
                let rho = ((p % n) as f64 + 0.5 - centre).hypot((p / n) as f64 + 0.5 - centre) / centre;
                if a > 0.0 && rho < 0.8 {
                    inner.push(v);
                } else if a > 0.0 && rho > 0.93 {
                    rim.push(v * v);
                }
            }
            let (a, b) = (mean(&run.strehl[100..200]), mean(&run.strehl[600..]));
            println!(
                "{label}, seed {seed}: Strehl over frames 100..200 {a:.3}, over the last 400 {b:.3}; DM phase: mean {:.2} rad inside 0.8 of the radius, RMS {:.2} rad beyond 0.93; RMS per radial order {}",
                mean(&inner),
                mean(&rim).sqrt(),
                order_power
                    .iter()
                    .map(|(n, (p, k))| format!("{n}:{:.2}", (p / *k as f64).sqrt()))
                    .collect::<Vec<_>>()
                    .join(" ")
            );
            early += a / 3.0;
            late += b / 3.0;
        }
        (early, late)
    };
    let (control_early, control_late) = windows(&paper_system_with_binning(1), "60-pixel camera");
    assert!(
        control_late > control_early - 0.02,
        "the control falls from {control_early:.3} to {control_late:.3}: no threshold to judge by"
    );
    let (early, late) = windows(&paper_system(), "the paper's 30-pixel camera");
    assert!(
        late > early - 0.02,
        "the pyramid alone falls from {early:.3} to {late:.3}"
    );
    assert!(
        early > control_early - 0.1,
        "the paper's system converges to {early:.3} only, the control to {control_early:.3}"
    );
}

/// Mean on-axis Strehl of `fields` (pupil fields on `amplitude`'s grid) after a static correction
/// `c` of the DM modes whose phases are `modes`, and its gradient in `c`:
/// `S(c) = mean |sum_x E(x) exp(-i c.Z(x))|^2 / |sum_x A(x)|^2`.
fn mean_strehl_after(fields: &[Vec<C64>], amplitude: &[f64], modes: &[Vec<f64>], c: &[f64]) -> (f64, Vec<f64>) {
    let norm = amplitude.iter().sum::<f64>().powi(2) * fields.len() as f64;
    let correction: Vec<C64> = (0..amplitude.len())
        .map(|x| C64::from_polar(1.0, -modes.iter().zip(c).map(|(z, c)| c * z[x]).sum::<f64>()))
        .collect();
    let (mut strehl, mut gradient) = (0.0, vec![0.0; c.len()]);
    for field in fields {
        let corrected: Vec<C64> = field.iter().zip(&correction).map(|(e, k)| e * k).collect();
        let total: C64 = corrected.iter().sum();
        strehl += total.norm_sqr() / norm;
        for (g, z) in gradient.iter_mut().zip(modes) {
            // dF/dc = -i sum_x Z(x) E(x) exp(-i c.Z(x)); dS/dc = 2 Re(conj(F) dF/dc).
            let derivative: C64 = corrected.iter().zip(z).map(|(e, z)| e * z).sum::<C64>() * C64::new(0.0, -1.0);
            *g += 2.0 * (total.conj() * derivative).re / norm;
        }
    }
    (strehl, gradient)
}

/// The static correction of the DM modes `modes` that maximises the mean Strehl of `fields`
/// (gradient ascent from no correction, the step grown on success and halved on failure).
fn strehl_optimal_correction(fields: &[Vec<C64>], amplitude: &[f64], modes: &[Vec<f64>]) -> Vec<f64> {
    let mut c = vec![0.0; modes.len()];
    let (mut best, mut gradient) = mean_strehl_after(fields, amplitude, modes, &c);
    let mut step = 0.05;
    while step > 1e-5 {
        let norm = gradient.iter().map(|g| g * g).sum::<f64>().sqrt();
        let trial: Vec<f64> = c.iter().zip(&gradient).map(|(c, g)| c + step * g / norm).collect();
        let (strehl, g) = mean_strehl_after(fields, amplitude, modes, &trial);
        if strehl > best {
            (c, best, gradient) = (trial, strehl, g);
            step *= 1.5;
        } else {
            step *= 0.5;
        }
    }
    c
}

/// Behind the pyramid alone, how the residual's halo reads in the lantern. The loop's two
/// lantern reconstructors (flux-matched linear, and the local gradient solve from the linear
/// reading, as `lantern loop` runs them), averaged over frames 100..1000: the gradient solve's
/// must recover at least half of the mean Strehl that the best static correction of the sensed
/// modes gains, and neither more than it (that correction found by maximising the frames' mean on-axis Strehl itself, no
/// lantern model in it). The paper's DM with the 60-pixel camera, D/r0 = 16 and 32 (1.55 um), 3
/// seeds. Printed: the fraction recovered, the RMS per mode between the mean reading and the best
/// correction, and each frame's error of both sensors against that frame's own Strehl-optimal
/// correction (RMS per mode about its mean over the frames; the pyramid reads the residual
/// without the NCPA, so the means differ), with how much of the lantern's a low pass at 30, 3 and
/// 0.3 Hz lets through (docs/closed-loop.md, "What the halo costs the lantern"). The ideal lantern
/// makes the ports and reads them. 47 s on 2 cores of an AMD EPYC (`cargo test
/// --release -p lantern-loop --test closed_loop the_lanterns_mean_reading -- --ignored
/// --nocapture`).
#[test]
#[ignore]
fn the_lanterns_mean_reading_under_the_halo_recovers_the_static_correction() {
    use lantern_model::gradient_retrieval::GradientRetrieval;
    let system = paper_system_with_binning(1);
    let model = system.lantern.model().clone();
    let linear = loop_linear(&model);
    let gradient = GradientRetrieval::new(&model, loop_gradient_settings(), Some(&linear));
    let reconstructors: [(&str, &(dyn Reconstructor + Sync)); 2] = [("linear", &linear), ("gradient", &gradient)];
    let sensed = system.lantern.sensed_dm_modes();
    let modes: Vec<Vec<f64>> = sensed
        .iter()
        .map(|&j| {
            let mut commands = vec![0.0; system.dm.n_modes()];
            commands[j] = 1.0;
            let mut phase = vec![0.0; system.pupil.amplitude.len()];
            system.dm.phase_into(&commands, &mut phase);
            phase
        })
        .collect();
    let mean_of = |rows: &[Vec<f64>]| -> Vec<f64> {
        (0..rows[0].len())
            .map(|j| rows.iter().map(|r| r[j]).sum::<f64>() / rows.len() as f64)
            .collect()
    };
    let difference = |a: &[Vec<f64>], b: &[Vec<f64>]| -> Vec<Vec<f64>> {
        a.iter()
            .zip(b)
            .map(|(a, b)| a.iter().zip(b).map(|(a, b)| a - b).collect())
            .collect()
    };
    // RMS per mode about the mean over the frames, and what a low pass at `cutoff_hz` passes of it.
    let fluctuation = |rows: &[Vec<f64>], cutoff_hz: Option<f64>| {
        let mean = mean_of(rows);
        let alpha = cutoff_hz.map_or(0.0, |f| lantern_loop::temporal_filter::filter_alpha(f, 800.0));
        let mut low = vec![0.0; mean.len()];
        let mut power = 0.0;
        for row in rows {
            for ((y, x), m) in low.iter_mut().zip(row).zip(&mean) {
                *y = alpha * *y + (1.0 - alpha) * (x - m);
            }
            power += low.iter().map(|y| y * y).sum::<f64>();
        }
        (power / (rows.len() * mean.len()) as f64).sqrt()
    };
    let amplitude = &system.pupil.amplitude;
    for d_over_r0 in [16.0, 32.0] {
        let spec = screen_spec(&system, d_over_r0);
        std::thread::scope(|scope| {
            let runs: Vec<_> = (1..=3u64)
                .map(|seed| {
                    let (system, spec, sensed, modes, reconstructors) =
                        (&system, &spec, &sensed, &modes, &reconstructors);
                    scope.spawn(move || {
                        let (mut fields, mut pyramid, mut frame_optimum) = (Vec::new(), Vec::new(), Vec::new());
                        let mut readings = vec![Vec::new(); reconstructors.len()];
                        let screen = InfinitePhaseScreen::new(spec, seed).unwrap();
                        let control = ControlSpec::default();
                        system
                            .run_observed(screen, Configuration::Single, &control, &|| (), &mut |view| {
                                if view.frame < control.lantern_start_frame {
                                    return;
                                }
                                let signal = system.lantern.signal(&system.lantern.measure(view.lantern_field, None));
                                for ((_, reconstructor), rows) in reconstructors.iter().zip(&mut readings) {
                                    let dm = system.lantern.to_dm(&reconstructor.reconstruct(&signal).unwrap());
                                    rows.push(sensed.iter().map(|&j| dm[j]).collect::<Vec<f64>>());
                                }
                                pyramid.push(sensed.iter().map(|&j| view.pyramid_reading[j]).collect::<Vec<f64>>());
                                let field = view.lantern_field.to_vec();
                                frame_optimum.push(strehl_optimal_correction(
                                    std::slice::from_ref(&field),
                                    amplitude,
                                    modes,
                                ));
                                fields.push(field);
                            })
                            .unwrap();
                        (seed, fields, readings, pyramid, frame_optimum)
                    })
                })
                .collect();
            for run in runs {
                let (seed, fields, readings, pyramid, frame_optimum) = run.join().unwrap();
                let best = strehl_optimal_correction(&fields, amplitude, &modes);
                let strehl = |c: &[f64]| mean_strehl_after(&fields, amplitude, &modes, c).0;
                let (none, optimal) = (strehl(&vec![0.0; modes.len()]), strehl(&best));
                let pyramid_error = fluctuation(&difference(&pyramid, &frame_optimum), None);
                println!(
                    "D/r0 {d_over_r0}, seed {seed}: mean Strehl {none:.4} uncorrected, {optimal:.4} at the best static correction; the pyramid's error against each frame's Strehl-optimal correction {pyramid_error:.3} rad RMS per mode"
                );
                assert!(
                    optimal > none + 0.005,
                    "D/r0 {d_over_r0}, seed {seed}: nothing to correct ({none:.4} against {optimal:.4}): the test cannot tell"
                );
                for ((name, _), rows) in reconstructors.iter().zip(&readings) {
                    let read = mean_of(rows);
                    let at_reading = strehl(&read);
                    let recovered = (at_reading - none) / (optimal - none);
                    let apart =
                        (read.iter().zip(&best).map(|(a, b)| (a - b).powi(2)).sum::<f64>() / read.len() as f64).sqrt();
                    let error = difference(rows, &frame_optimum);
                    println!(
                        "  {name}: mean reading {at_reading:.4}, {:.0} % of the best correction's gain, {apart:.3} rad RMS per mode from it; error against each frame's optimum {:.3} rad RMS per mode, through a low pass at 30 / 3 / 0.3 Hz {:.3} / {:.3} / {:.3}",
                        100.0 * recovered,
                        fluctuation(&error, None),
                        fluctuation(&error, Some(30.0)),
                        fluctuation(&error, Some(3.0)),
                        fluctuation(&error, Some(0.3))
                    );
                    assert!(
                        at_reading <= optimal + 1e-9,
                        "D/r0 {d_over_r0}, seed {seed}, {name}: the mean reading {at_reading} beats the optimiser's {optimal}"
                    );
                    // The linear reading is biased by the halo at D/r0 = 32 (printed, not asserted).
                    assert!(
                        *name == "linear" || recovered >= 0.5,
                        "D/r0 {d_over_r0}, seed {seed}, {name}: the mean reading recovers {recovered:.2} of the static correction's gain"
                    );
                }
            }
        });
    }
}
