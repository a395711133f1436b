//! The beam-propagated basis of a lantern: convergence in dz and dx on a small lantern, the
//! paper's lantern in an ignored (long) test.

use lantern_model::bpm::BpmSettings;
use lantern_model::bpm_basis::BasisRun;
use lantern_model::input_basis::InputBasis;
use lantern_model::lantern_geometry::{Core, LanternGeometry, TaperProfile};
use lantern_model::{C64, Grid};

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

fn basis(geometry: &LanternGeometry, dx_um: f64, dz_um: f64) -> InputBasis {
    let run = BasisRun {
        geometry: geometry.clone(),
        settings: BpmSettings {
            dx_um,
            dz_um,
            width_um: 128.0,
            ..BpmSettings::default()
        },
        reference_index: None,
        window_um: 64.0,
    }
    .validated()
    .unwrap();
    let (window, _) = run.window().unwrap();
    let fields: Vec<C64> = run
        .propagate_all(None, &|| {})
        .unwrap()
        .into_iter()
        .flat_map(|p| p.field)
        .collect();
    InputBasis::new(window, fields, vec!["p".into(); geometry.ports()]).unwrap()
}

/// Samples `b` (on a grid of pitch `factor` times finer) at the pixel centres of `coarse` by
/// averaging `factor x factor` blocks.
fn coarsen(b: &InputBasis, coarse: &Grid, factor: usize) -> InputBasis {
    let mut fields = Vec::new();
    for k in 0..b.len() {
        let f = b.field(k);
        for iy in 0..coarse.ny {
            for ix in 0..coarse.nx {
                let mut sum = C64::default();
                for dy in 0..factor {
                    for dx in 0..factor {
                        sum += f[(iy * factor + dy) * b.grid.nx + ix * factor + dx];
                    }
                }
                fields.push(sum / (factor * factor) as f64);
            }
        }
    }
    InputBasis::new(coarse.clone(), fields, b.labels.clone()).unwrap()
}

/// Worst fraction of a field's power outside the span of the other basis.
fn span_distance(a: &InputBasis, b: &InputBasis) -> f64 {
    let q = b.orthonormalised().unwrap();
    (0..a.len())
        .map(|k| {
            let f = a.field(k);
            let projected = q.synthesize(&q.project(f));
            let residual: f64 = f.iter().zip(&projected).map(|(x, y)| (x - y).norm_sqr()).sum();
            residual / f.iter().map(|x| x.norm_sqr()).sum::<f64>()
        })
        .fold(0.0, f64::max)
}

#[test]
fn small_lantern_basis_converges_in_dz_and_dx() {
    let g = small_lantern();
    let (b50, b25, b12) = (basis(&g, 1.0, 50.0), basis(&g, 1.0, 25.0), basis(&g, 1.0, 12.5));
    let (d1, d2) = (span_distance(&b50, &b12), span_distance(&b25, &b12));
    assert!(d2 < 1e-3, "halving dz from 25 um changes the span by {d2:e}");
    assert!(d2 < d1 / 2.5, "dz convergence: {d1:e} then {d2:e}");
    // Powers converge at second order too.
    let power = |b: &InputBasis| -> Vec<f64> { b.gram().iter().step_by(b.len() + 1).map(|z| z.re).collect() };
    let (p50, p25, p12) = (power(&b50), power(&b25), power(&b12));
    for k in 0..3 {
        let (e1, e2) = ((p50[k] - p12[k]).abs(), (p25[k] - p12[k]).abs());
        assert!(e2 < e1 / 2.5, "port {k}: power {} {} {}", p50[k], p25[k], p12[k]);
    }
    // Halving dx (at dz = 25 um): the fine basis, averaged onto the coarse pixels, spans the same fields.
    let fine = basis(&g, 0.5, 25.0);
    let d_dx = span_distance(&coarsen(&fine, &b25.grid, 2), &b25);
    assert!(d_dx < 2e-2, "halving dx changes the span by {d_dx:e}");
}

/// The paper's lantern on the paper's transverse grid converges in dz: from 12.5 um to 6.25 um
/// its span moves by 6.1e-4 of a field's power (from 50 to 25 um, the paper's step, by 8.0e-3,
/// and from 25 to 12.5 um by 5.9e-3: not yet in the asymptotic range). About 5 minutes on two
/// cores (`cargo test --release -p lantern-model --test bpm_basis -- --ignored --nocapture`).
#[test]
#[ignore]
fn paper_lantern_basis_converges() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../examples/paper-19port.toml");
    let g = LanternGeometry::load(std::path::Path::new(path)).unwrap();
    let run = |dz_um: f64| {
        let run = BasisRun {
            geometry: g.clone(),
            settings: BpmSettings {
                dz_um,
                ..BpmSettings::default()
            },
            reference_index: None,
            window_um: 128.0,
        };
        let (window, _) = run.window().unwrap();
        let ports = run.propagate_all(None, &|| {}).unwrap();
        let powers: Vec<f64> = ports.iter().map(|p| *p.power_along_z.last().unwrap()).collect();
        let fields = ports.into_iter().flat_map(|p| p.field).collect();
        (InputBasis::new(window, fields, vec!["p".into(); 19]).unwrap(), powers)
    };
    let (coarse, p_coarse) = run(12.5);
    let (fine, p_fine) = run(6.25);
    let d = span_distance(&coarse, &fine);
    println!("span distance dz 12.5 vs 6.25: {d:e}\npowers at 12.5 um: {p_coarse:?}\npowers at 6.25 um: {p_fine:?}");
    assert!(d < 1e-3, "halving dz changes the span by {d:e}");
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
        let power_gap = (own.power_along_z.last().unwrap() - all[port].power_along_z.last().unwrap()).abs();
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
