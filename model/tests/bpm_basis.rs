//! The beam-propagated basis of a lantern against what must hold: it converges in what the ports
//! see (port intensities on random screens and the Jacobian at flat, at dz and dz/2), no port
//! leaves the lantern with more power than it was launched with, forward propagation agrees with
//! the basis (reciprocity), mirrored ports equal their own propagation. The paper's lantern in
//! ignored (long) tests.

use lantern_model::bpm::BpmSettings;
use lantern_model::bpm_basis::BasisRun;
use lantern_model::input_basis::InputBasis;
use lantern_model::lantern_geometry::{Core, LanternGeometry, TaperProfile};
use lantern_model::model_comparison::{ModelComparison, compare_models};
use lantern_model::{C64, Injection, LanternModel, LanternOptics};
use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};

/// A 3-port lantern, 6 mm long, tapered by 4.
fn small_lantern() -> LanternGeometry {
    let core = |x_um: f64, y_um: f64| Core {
        x_um,
        y_um,
        radius_um: 0.55,
    };
    LanternGeometry {
        wavelength_um: 1.55,
        jacket_index: (1.4504f64 * 1.4504 - 0.125 * 0.125).sqrt(),
        cladding_index: 1.4504,
        core_index: 1.46076,
        cladding_radius_um: 10.0,
        length_um: 6000.0,
        taper_factor: 4.0,
        taper: TaperProfile::Linear,
        cores: vec![core(0.0, 0.0), core(5.0, 0.0), core(-2.5, 4.33)],
    }
}

/// The small lantern's run on a 128 um grid, the entrance's 64 um kept.
fn small_run(settings: BpmSettings) -> BasisRun {
    BasisRun {
        geometry: small_lantern(),
        settings: BpmSettings {
            width_um: 128.0,
            ..settings
        },
        reference_index: None,
        window_um: 64.0,
    }
    .validated()
    .unwrap()
}

/// The basis of a run.
fn basis(run: &BasisRun) -> InputBasis {
    let (window, _) = run.window().unwrap();
    let fields: Vec<C64> = run
        .propagate_all(None, &|| {})
        .unwrap()
        .into_iter()
        .flat_map(|p| p.field)
        .collect();
    InputBasis::new(window, fields, vec!["p".into(); run.geometry.ports()]).unwrap()
}

/// The lantern model of a basis behind f/3 (the small lantern's entrance), sensing Noll 2..6.
fn model(basis: InputBasis) -> LanternModel {
    let n = basis.len();
    let mut identity = vec![C64::default(); n * n];
    for p in 0..n {
        identity[p * n + p] = C64::new(1.0, 0.0);
    }
    let injection = Injection {
        f_number: 3.0,
        ..Injection::default()
    };
    LanternOptics::new(injection, &[2, 3, 4, 5, 6], basis, identity)
        .unwrap()
        .collapse()
        .unwrap()
}

/// 300 screens of the paper's draw (RMS uniform in [0, 1] rad) over `m` modes.
fn screens(m: usize) -> Vec<f64> {
    let mut rng = StdRng::seed_from_u64(7);
    (0..300)
        .flat_map(|_| {
            let c: Vec<f64> = (0..m).map(|_| rng.random_range(-1.0..1.0)).collect();
            let norm = c.iter().map(|v| v * v).sum::<f64>().sqrt();
            let rms: f64 = rng.random_range(0.0..1.0);
            c.into_iter().map(move |v| v * rms / norm)
        })
        .collect()
}

fn compare(a: &LanternModel, b: &LanternModel) -> ModelComparison {
    compare_models(a, b, &screens(b.n_modes())).unwrap()
}

/// In what the ports see, the small lantern's basis converges at second order in dz with one
/// solve, and faster with the default extrapolation, which halving dz moves by less than 1e-3.
#[test]
fn small_lantern_basis_converges_in_port_intensities() {
    let model_at = |dz_um: f64, richardson: bool| {
        model(basis(&small_run(BpmSettings {
            dz_um,
            richardson,
            ..BpmSettings::default()
        })))
    };
    let plain: Vec<LanternModel> = [50.0, 25.0, 12.5].iter().map(|&dz| model_at(dz, false)).collect();
    let (d1, d2) = (compare(&plain[0], &plain[1]), compare(&plain[1], &plain[2]));
    let ratio = d1.intensity_median / d2.intensity_median;
    println!(
        "one solve: 50 vs 25 um {:.3e} (median), 25 vs 12.5 um {:.3e}: ratio {ratio:.2}",
        d1.intensity_median, d2.intensity_median
    );
    assert!((3.0..6.0).contains(&ratio), "not second order: ratio {ratio}");
    let dz = BpmSettings::default().dz_um;
    let (default, half) = (model_at(dz, true), model_at(0.5 * dz, true));
    let d = compare(&default, &half);
    println!(
        "extrapolated: {dz} vs {} um {:.3e} (median), {:.3e} (worst), Jacobian {:.3e}",
        0.5 * dz,
        d.intensity_median,
        d.intensity_max,
        d.jacobian_at_flat
    );
    assert!(d.intensity_median < 1e-3 && d.intensity_max < 5e-3, "{d:?}");
    assert!(d.jacobian_at_flat < 1e-3, "{d:?}");
    assert!(
        d.intensity_median < d2.intensity_median / 4.0,
        "the extrapolation gains little: {d:?}"
    );
}

/// No port leaves with more power than it was launched with, in any solve; where nothing absorbs
/// (no PML) the scheme keeps the power to 1e-9 along the whole taper, grid scaling included.
#[test]
fn power_never_exceeds_the_launch() {
    for pml_strength in [1.2, 0.0] {
        let run = small_run(BpmSettings {
            dz_um: 50.0,
            pml_strength,
            ..BpmSettings::default()
        });
        for port in run.propagate_all(None, &|| {}).unwrap() {
            let worst = port.power_along_z.iter().copied().fold(0.0, f64::max);
            assert!(worst <= 1.0 + 1e-12, "port {}: power {worst}", port.port);
            if pml_strength == 0.0 {
                for p in &port.power_at_entrance {
                    assert!(
                        (p - 1.0).abs() < 1e-9,
                        "port {}: power {p} without absorption",
                        port.port
                    );
                }
            }
        }
    }
}

/// Reciprocity to the solver's precision: an entrance field propagated forward to the single-mode
/// end and read on each port's LP01 mode gives the amplitude the basis overlap gives, for each
/// solve (one field, a focal spot with a random phase, on the tapered grid, PML included).
#[test]
fn forward_propagation_agrees_with_the_basis() {
    let run = small_run(BpmSettings {
        dz_um: 100.0,
        richardson: false,
        ..BpmSettings::default()
    });
    let b = basis(&run);
    let mut rng = StdRng::seed_from_u64(3);
    let phase: Vec<f64> = (0..4).map(|_| rng.random_range(-1.0..1.0)).collect();
    let field: Vec<C64> = b.grid.evaluate(|x, y| {
        let r2 = (x * x + y * y) / 36.0;
        C64::from_polar(
            (-r2).exp(),
            phase[0] * x / 6.0 + phase[1] * y / 6.0 + phase[2] * r2 + phase[3] * x * y / 36.0,
        )
    });
    let via_basis = b.project(&field);
    let forward = run.forward_amplitudes(&field).unwrap();
    let scale = via_basis.iter().map(|z| z.norm()).fold(0.0, f64::max);
    let mut worst = 0.0f64;
    for (p, (a, f)) in via_basis.iter().zip(&forward).enumerate() {
        let gap = (a - f).norm() / scale;
        worst = worst.max(gap);
        assert!(gap < 1e-8, "port {p}: basis {a}, forward {f} ({gap:e})");
    }
    println!("forward propagation vs the basis: {worst:e} of the largest amplitude");
    let extrapolated = small_run(BpmSettings {
        dz_um: 100.0,
        ..BpmSettings::default()
    });
    assert!(extrapolated.forward_amplitudes(&field).is_err());
}

/// The paper's lantern converges in what the ports see, on 300 screens of the paper's draw: the
/// default basis (extrapolated from dz = 25 and 12.5 um) moves by less than 1e-3 (median; 5e-3 at
/// worst; its Jacobian at flat 1e-3) when its steps are halved, and is within 1e-3 of the
/// extrapolation at an eighth of its steps; one solve (25, 12.5, 6.25 um) and the extrapolation
/// both converge at second order, the extrapolation with a constant 33 times smaller. The solves
/// are shared through a cache in a temporary folder. About an hour on two shared cores (3510 s
/// measured; `cargo test --release -p lantern-model --test bpm_basis
/// paper_lantern_basis_converges_in_dz -- --ignored --nocapture`).
#[test]
#[ignore]
fn paper_lantern_basis_converges_in_dz() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../examples/paper-19port.toml");
    let g = LanternGeometry::load(std::path::Path::new(path)).unwrap();
    let cache = std::env::temp_dir().join(format!("lantern-dz-convergence-{}", std::process::id()));
    std::fs::create_dir_all(&cache).unwrap();
    let model_at = |dz_um: f64, richardson: bool| {
        let run = BasisRun {
            geometry: g.clone(),
            settings: BpmSettings {
                dz_um,
                richardson,
                ..BpmSettings::default()
            },
            reference_index: None,
            window_um: 128.0,
        };
        let fields = run.propagate_all(Some(&cache), &|| {}).unwrap();
        let (window, _) = run.window().unwrap();
        let labels = vec!["p".into(); fields.len()];
        paper_model(InputBasis::new(window, fields.into_iter().flat_map(|p| p.field).collect(), labels).unwrap())
    };
    let dz = BpmSettings::default().dz_um;
    let extrapolated: Vec<LanternModel> = [1.0, 0.5, 0.25, 0.125].iter().map(|f| model_at(f * dz, true)).collect();
    let plain: Vec<LanternModel> = [1.0, 0.5, 0.25].iter().map(|f| model_at(f * dz, false)).collect();
    let row = |name: &str, d: &ModelComparison| {
        println!(
            "{name}: {:.3e} median, {:.3e} worst, Jacobian {:.3e}",
            d.intensity_median, d.intensity_max, d.jacobian_at_flat
        );
    };
    let (p1, p2) = (compare(&plain[0], &plain[1]), compare(&plain[1], &plain[2]));
    row(&format!("one solve, {dz} vs {} um", 0.5 * dz), &p1);
    row(&format!("one solve, {} vs {} um", 0.5 * dz, 0.25 * dz), &p2);
    let steps: Vec<ModelComparison> = (0..3)
        .map(|k| compare(&extrapolated[k], &extrapolated[k + 1]))
        .collect();
    for (k, d) in steps.iter().enumerate() {
        let f = 0.5f64.powi(k as i32);
        row(&format!("extrapolated, {} vs {} um", f * dz, 0.5 * f * dz), d);
    }
    let reference = compare(&extrapolated[0], &extrapolated[3]);
    row(
        &format!("default vs the extrapolation at {} um", 0.125 * dz),
        &reference,
    );
    // The paper's step, alone and extrapolated, against the default (results page).
    let (paper, paper_extrapolated) = (model_at(2.0 * dz, false), model_at(2.0 * dz, true));
    let (pp, pe) = (
        compare(&paper, &extrapolated[0]),
        compare(&paper_extrapolated, &extrapolated[0]),
    );
    row(&format!("one solve at {} um vs the default", 2.0 * dz), &pp);
    row(&format!("extrapolated from {} um vs the default", 2.0 * dz), &pe);
    std::fs::remove_dir_all(&cache).ok();
    let ratio = p1.intensity_median / p2.intensity_median;
    assert!((3.0..6.0).contains(&ratio), "one solve not second order: ratio {ratio}");
    let d = &steps[0];
    assert!(
        d.intensity_median < 1e-3 && d.intensity_max < 5e-3 && d.jacobian_at_flat < 1e-3,
        "{d:?}"
    );
    assert!(
        steps[1].intensity_median < d.intensity_median / 2.0,
        "no faster than first order: {steps:?}"
    );
    assert!(
        reference.intensity_median < 1e-3 && reference.jacobian_at_flat < 1e-3,
        "{reference:?}"
    );
}

/// The paper's lantern model (f/6.5, Noll 2..10) of a basis.
fn paper_model(basis: InputBasis) -> LanternModel {
    let n = basis.len();
    let mut identity = vec![C64::default(); n * n];
    for p in 0..n {
        identity[p * n + p] = C64::new(1.0, 0.0);
    }
    LanternOptics::new(Injection::default(), &(2..=10).collect::<Vec<_>>(), basis, identity)
        .unwrap()
        .collapse()
        .unwrap()
}

/// The paper's lantern in the transverse grid and the absorbing layers: the default basis against
/// the same with the pitch halved everywhere (1024 pixels), and with the PML doubled (16 cells),
/// each within the 1e-3 (median) that the dz convergence meets. The grid is not there yet: this
/// test fails on the pitch (docs/validation.md). About 22 minutes on two cores (`cargo test --release -p lantern-model --test bpm_basis paper_lantern_basis_converges_in_dx -- --ignored --nocapture`).
#[test]
#[ignore]
fn paper_lantern_basis_converges_in_dx_and_pml() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../examples/paper-19port.toml");
    let g = LanternGeometry::load(std::path::Path::new(path)).unwrap();
    let model_with = |settings: BpmSettings| {
        let run = BasisRun {
            geometry: g.clone(),
            settings,
            reference_index: None,
            window_um: 128.0,
        };
        paper_model(basis(&run))
    };
    let default = model_with(BpmSettings::default());
    let finer = model_with(BpmSettings {
        dx_um: 0.5,
        ..BpmSettings::default()
    });
    let thicker = model_with(BpmSettings {
        pml_cells: 16,
        ..BpmSettings::default()
    });
    let (dx, pml) = (compare(&default, &finer), compare(&default, &thicker));
    println!("halving dx: {dx:?}\ndoubling the PML: {pml:?}");
    assert!(pml.intensity_median < 1e-3, "{pml:?}");
    assert!(dx.intensity_median < 1e-3, "{dx:?}");
}

/// A port that a mirror of the lantern maps onto another port's core gets that port's field
/// mirrored, equal to its own propagation to rounding; a lantern without the symmetry propagates
/// every port, and the paper's lantern needs 7 propagations for its 19 ports.
#[test]
fn mirrored_ports_equal_their_own_propagation() {
    let core = |x_um: f64, y_um: f64| Core {
        x_um,
        y_um,
        radius_um: 0.55,
    };
    let symmetric = LanternGeometry {
        cores: vec![
            core(0.0, 0.0),
            core(5.0, 0.0),
            core(0.0, 5.0),
            core(-5.0, 0.0),
            core(0.0, -5.0),
        ],
        length_um: 2000.0,
        ..small_lantern()
    };
    let run = BasisRun {
        geometry: symmetric,
        settings: BpmSettings {
            width_um: 112.0,
            ..BpmSettings::default()
        },
        reference_index: None,
        window_um: 48.0,
    }
    .validated()
    .unwrap();
    let sources: Vec<Option<usize>> = run.mirror_sources().iter().map(|s| s.map(|(q, _)| q)).collect();
    assert_eq!(sources, [None, None, None, Some(1), Some(2)]);
    let all = run.propagate_all(None, &|| {}).unwrap();
    for port in [3, 4] {
        let own = run.propagate_port(port, &|| {}).unwrap();
        let norm = own.field.iter().map(|z| z.norm_sqr()).sum::<f64>().sqrt();
        let worst = own
            .field
            .iter()
            .zip(&all[port].field)
            .map(|(a, b)| (a - b).norm())
            .fold(0.0, f64::max);
        assert!(
            worst < 1e-12 * norm,
            "port {port}: mirrored field off by {worst:e} of {norm:e}"
        );
        let power_gap = (own.power_at_entrance[0] - all[port].power_at_entrance[0]).abs();
        assert!(power_gap < 1e-12, "port {port}: power {power_gap:e}");
    }
    // Turning one core off its mirror image breaks the symmetry.
    let mut broken = run.clone();
    broken.geometry.cores[4].x_um = 0.1;
    assert!(broken.mirror_sources().iter().all(Option::is_none));
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../examples/paper-19port.toml");
    let paper = BasisRun {
        geometry: LanternGeometry::load(std::path::Path::new(path)).unwrap(),
        ..run
    };
    assert_eq!(paper.mirror_sources().iter().filter(|s| s.is_none()).count(), 7);
}

/// The scaled frame in which the grid follows the taper (its lens phase and its Laplacian over
/// `sigma^2`) against a uniform grid as fine as its entrance everywhere: the port intensities
/// agree to the grid's error at the large end (a wrong sign or a missing lens phase would send the
/// light elsewhere altogether), and closer when both pitches are halved.
#[test]
fn the_scaled_frame_matches_a_uniform_fine_grid() {
    let at = |dx_um: f64, follows: bool| {
        let run = small_run(BpmSettings {
            dx_um,
            grid_follows_taper: follows,
            ..BpmSettings::default()
        });
        model(basis(&run))
    };
    // The small run's grid is 128 um wide and keeps 64 um: the grid tapers by 128 / (1.2 x 64).
    let taper = 128.0 / (1.2 * 64.0);
    let coarse = compare(&at(1.0, true), &at(1.0 / taper, false));
    let fine = compare(&at(0.5, true), &at(0.5 / taper, false));
    println!(
        "scaled vs uniform grid: {:.3e} median, {:.3e} worst at 1 um; {:.3e}, {:.3e} at 0.5 um",
        coarse.intensity_median, coarse.intensity_max, fine.intensity_median, fine.intensity_max
    );
    assert!(coarse.intensity_median < 0.05, "{coarse:?}");
    assert!(
        fine.intensity_median < coarse.intensity_median / 3.0,
        "{coarse:?} {fine:?}"
    );
}
