//! The beam propagator against what must hold: a fibre's fundamental mode propagates unchanged at
//! its effective index, a lossless scheme conserves power, the PML absorbs what leaves.

use lantern_model::bpm::{BpmSettings, Field, Propagator};
use lantern_model::fibre_modes::StepIndexFibre;
use lantern_model::lantern_geometry::{Core, LanternGeometry, TaperProfile};
use lantern_model::{C64, Grid};

const N_CORE: f64 = 1.46076;
const N_CLAD: f64 = 1.4504;

/// A straight fibre (no taper) with the paper's single-mode core, in a cladding wider than the
/// window.
fn straight_fibre() -> LanternGeometry {
    LanternGeometry {
        wavelength_um: 1.55,
        jacket_index: 1.444,
        cladding_index: N_CLAD,
        core_index: N_CORE,
        cladding_radius_um: 400.0,
        length_um: 10_000.0,
        taper_factor: 1.0,
        taper: TaperProfile::Linear,
        cores: vec![Core {
            x_um: 0.0,
            y_um: 0.0,
            radius_um: 2.2,
        }],
    }
}

fn lp01(grid: &Grid) -> (Field, f64) {
    let fibre = StepIndexFibre {
        core_radius_um: 2.2,
        core_index: N_CORE,
        cladding_index: N_CLAD,
        wavelength_um: 1.55,
    };
    let mode = fibre.guided_modes().unwrap()[0];
    let samples: Vec<C64> = fibre
        .sample(&mode, grid, 0.0, 0.0)
        .into_iter()
        .map(|v| C64::new(v, 0.0))
        .collect();
    (Field::from_complex(grid.nx, &samples), mode.effective_index)
}

fn overlap(a: &Field, b: &Field) -> C64 {
    a.to_complex()
        .iter()
        .zip(b.to_complex())
        .map(|(x, y)| x.conj() * y)
        .sum()
}

/// A propagator through the straight fibre at reference index `n0`, the fibre's `n^2` and its LP01
/// mode sampled on the grid.
fn launched_fibre(settings: &BpmSettings, n0: f64) -> (Propagator, Vec<f64>, Field) {
    let prop = Propagator::new(settings, 1.55, n0).unwrap();
    let mut n2 = vec![0.0; prop.grid().len()];
    straight_fibre().index_squared(prop.grid(), 0.0, &mut n2);
    let (mode, _) = lp01(prop.grid());
    (prop, n2, mode)
}

/// `(neff from the phase advance, overlap with the launched mode)` after 10 mm.
fn propagate_mode(settings: &BpmSettings, n0: f64) -> (f64, f64) {
    let (mut prop, n2, mode) = launched_fibre(settings, n0);
    let mut field = mode.clone();
    let steps = (10_000.0 / settings.dz_um) as usize;
    // Unwrapped phase of <mode, psi> over the second half (after the launch transient).
    let (mut phase, mut phase_at_half) = (0.0, 0.0);
    let mut previous = overlap(&mode, &field);
    for s in 0..steps {
        prop.step(&mut field, &n2);
        let current = overlap(&mode, &field);
        phase += (current / previous).arg();
        previous = current;
        if s + 1 == steps / 2 {
            phase_at_half = phase;
        }
    }
    let k0 = 2.0 * std::f64::consts::PI / 1.55;
    let rate = (phase - phase_at_half) / ((steps - steps / 2) as f64 * settings.dz_um);
    // The paraxial equation advances a mode of index n at k0 (n^2 - n0^2) / (2 n0).
    let n_bpm = (n0 * n0 + 2.0 * n0 * rate / k0).sqrt();
    (
        n_bpm,
        overlap(&mode, &field).norm_sqr() / (mode.norm_sqr() * field.norm_sqr()),
    )
}

fn lp01_index() -> f64 {
    let fibre = StepIndexFibre {
        core_radius_um: 2.2,
        core_index: N_CORE,
        cladding_index: N_CLAD,
        wavelength_um: 1.55,
    };
    fibre.guided_modes().unwrap()[0].effective_index
}

/// On the paper's grid the LP01 mode stays itself (overlap >= 0.999 after 10 mm, reference index
/// at the mode). Its phase advance gives the LP solver's effective index to the accuracy of the
/// grid's own LP01 mode: 4.0e-5 at 1 um, where the 2.2 um core is 4.4 pixels across (the discrete
/// operator's eigenvalue, computed apart, is off by as much, with fourth-order differences too:
/// the sampled core, not the differences, limits it), and within the 1e-5 at 0.5 um.
#[test]
fn fundamental_mode_propagates_unchanged_at_its_effective_index() {
    let neff = lp01_index();
    let (n_paper, overlap_paper) = propagate_mode(&BpmSettings::default(), neff);
    assert!(overlap_paper >= 0.999, "overlap after 10 mm: {overlap_paper}");
    let error_1um = (n_paper - neff).abs();
    assert!(error_1um < 5e-5, "BPM {n_paper} vs LP solver {neff}");
    let fine = BpmSettings {
        dx_um: 0.5,
        width_um: 96.0,
        ..BpmSettings::default()
    };
    let (n_fine, _) = propagate_mode(&fine, neff);
    let error_half = (n_fine - neff).abs();
    assert!(
        error_half < 1e-5 && error_half < error_1um / 3.0,
        "no second-order convergence: {error_1um:e} at 1 um, {error_half:e} at 0.5 um"
    );
}

/// Without absorbing layers the step keeps `|(1 + Y) psi|` to rounding, whatever the field does.
#[test]
fn the_step_keeps_its_invariant_without_absorbing_layers() {
    let settings = BpmSettings {
        pml_strength: 0.0,
        ..BpmSettings::default()
    };
    let (mut prop, n2, mut field) = launched_fibre(&settings, lp01_index());
    let i1 = prop.invariant(&field, &n2);
    for _ in 0..200 {
        prop.step(&mut field, &n2);
    }
    let i2 = prop.invariant(&field, &n2);
    assert!(
        (i2 / i1 - 1.0).abs() < 1e-12,
        "invariant changed by {:e}",
        i2 / i1 - 1.0
    );
}

/// Largest change of a guided mode's power over 10 mm, once 12 mm have carried what the launch
/// radiates into the PML of a 64 um window (where the PML begins, 24 um from the core, the mode's
/// power density is 9e-9 of its peak).
fn guided_power_change(dz_um: f64) -> f64 {
    let settings = BpmSettings {
        dz_um,
        width_um: 64.0,
        ..BpmSettings::default()
    };
    let (mut prop, n2, mut field) = launched_fibre(&settings, lp01_index());
    for _ in 0..(12_000.0 / dz_um) as usize {
        prop.step(&mut field, &n2);
    }
    let p1 = prop.power(&field);
    let mut worst = 0.0f64;
    for _ in 0..(10_000.0 / dz_um) as usize {
        prop.step(&mut field, &n2);
        worst = worst.max((prop.power(&field) / p1 - 1.0).abs());
    }
    worst
}

/// Power is conserved in a lossless guide away from the boundary: to 1e-6 over 10 mm at
/// dz = 12.5 um (measured 2.9e-7), and to 1e-5 at the paper's 50 um (6.7e-6), where the
/// Peaceman-Rachford split keeps its invariant, not the power, to O(dz^2).
#[test]
fn guided_power_is_conserved_away_from_the_boundary() {
    let (at_50, at_12) = (guided_power_change(50.0), guided_power_change(12.5));
    assert!(at_12 < 1e-6, "power changed by {at_12:e} over 10 mm at dz = 12.5 um");
    assert!(at_50 < 1e-5, "power changed by {at_50:e} over 10 mm at dz = 50 um");
    assert!(at_12 < at_50 / 4.0, "no convergence in dz: {at_50:e} then {at_12:e}");
}

#[test]
fn a_tilted_beam_leaving_the_window_is_absorbed() {
    let settings = BpmSettings {
        width_um: 128.0,
        ..BpmSettings::default()
    };
    let mut prop = Propagator::new(&settings, 1.55, N_CLAD).unwrap();
    let grid = prop.grid().clone();
    let n2 = vec![N_CLAD * N_CLAD; grid.len()];
    let k = 2.0 * std::f64::consts::PI / 1.55 * N_CLAD;
    let kx = k * (6.0f64).to_radians().sin();
    let beam: Vec<C64> = grid.evaluate(|x, y| C64::from_polar((-(x * x + y * y) / 100.0).exp(), kx * x));
    let mut field = Field::from_complex(grid.nx, &beam);
    let p0 = field.norm_sqr();
    for _ in 0..(10_000.0 / settings.dz_um) as usize {
        prop.step(&mut field, &n2);
    }
    let left = field.norm_sqr() / p0;
    assert!(left < 1e-4, "power left in the window: {left:e}");
}
