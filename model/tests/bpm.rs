//! The beam propagator against what must hold: a fibre's modes propagate unchanged at their
//! effective indices, the scheme conserves power exactly where nothing absorbs, the PML absorbs
//! what leaves.

use lantern_model::bpm::{BpmSettings, Field, Propagator, Reference, StepPoint};
use lantern_model::bpm_basis::{mesh_steps, z_mesh_um};
use lantern_model::fibre_modes::{Orientation, StepIndexFibre};
use lantern_model::lantern_geometry::{Core, LanternGeometry, TaperProfile};
use lantern_model::{C64, Grid};

const N_CORE: f64 = 1.46076;
const N_CLAD: f64 = 1.4504;
/// The paper's jacket: cladding NA 0.125.
const N_JACKET: f64 = 1.4450035155666576;

/// A straight fibre (no taper), `length_um` long, of one core of `radius_um` at the centre in a
/// cladding of `cladding_radius_um`.
fn straight_fibre(cladding_radius_um: f64, radius_um: f64, length_um: f64) -> LanternGeometry {
    LanternGeometry {
        wavelength_um: 1.55,
        jacket_index: N_JACKET,
        cladding_index: N_CLAD,
        core_index: N_CORE,
        cladding_radius_um,
        length_um,
        taper_factor: 1.0,
        taper: TaperProfile::Linear,
        cores: vec![Core {
            x_um: 0.0,
            y_um: 0.0,
            radius_um,
        }],
    }
}

/// The paper's single-mode core.
fn lp01_fibre() -> StepIndexFibre {
    StepIndexFibre {
        core_radius_um: 2.2,
        core_index: N_CORE,
        cladding_index: N_CLAD,
        wavelength_um: 1.55,
    }
}

/// Real samples of a fibre mode as a field.
fn sampled(fibre: &StepIndexFibre, mode: &lantern_model::fibre_modes::LpMode, grid: &Grid) -> Field {
    let samples: Vec<C64> = fibre
        .sample(mode, grid, 0.0, 0.0)
        .into_iter()
        .map(|v| C64::new(v, 0.0))
        .collect();
    Field::from_complex(grid.nx, &samples)
}

/// Propagates `field` over `length_um` of the z-invariant profile `n2` on the lantern bases' mesh
/// (steps of `dz_um`, an eighth of it at the ends), `after_step` after each step.
fn run(
    prop: &mut Propagator,
    n2: &[f64],
    field: &mut Field,
    length_um: f64,
    dz_um: f64,
    after_step: &mut dyn FnMut(&Field),
) {
    let reference = Reference {
        n0: prop.n0(),
        pitch_um: prop.grid().delta,
    };
    let mut index_at = |_: StepPoint, out: &mut [f64]| {
        out.copy_from_slice(n2);
        reference
    };
    let mesh = z_mesh_um(length_um, mesh_steps(length_um, dz_um));
    let steps: Vec<f64> = mesh.windows(2).map(|w| w[1] - w[0]).collect();
    prop.propagate(field, &steps, &mut index_at, after_step);
}

fn overlap(a: &Field, b: &Field) -> C64 {
    a.to_complex()
        .iter()
        .zip(b.to_complex())
        .map(|(x, y)| x.conj() * y)
        .sum()
}

/// A propagator through `fibre` at reference index `n0` and the fibre's `n^2`.
fn through(settings: &BpmSettings, fibre: &LanternGeometry, n0: f64) -> (Propagator, Vec<f64>) {
    let prop = Propagator::new(settings, 1.55, n0).unwrap();
    let mut n2 = vec![0.0; prop.grid().len()];
    fibre.index_squared(prop.grid(), 0.0, &mut n2);
    (prop, n2)
}

/// `(neff from the phase advance over the second half, overlap with the launched mode)` of the
/// LP01 mode after 10 mm of the straight single-mode fibre, the reference index at the mode.
fn propagate_lp01(settings: &BpmSettings) -> (f64, f64) {
    let neff = lp01_fibre().guided_modes().unwrap()[0].effective_index;
    let (mut prop, n2) = through(settings, &straight_fibre(400.0, 2.2, 10_000.0), neff);
    let mode = sampled(&lp01_fibre(), &lp01_fibre().guided_modes().unwrap()[0], prop.grid());
    let mut field = mode.clone();
    let mut phases = Vec::new();
    let mut previous = overlap(&mode, &field);
    let mut phase = 0.0;
    run(&mut prop, &n2, &mut field, 10_000.0, settings.dz_um, &mut |f| {
        let current = overlap(&mode, f);
        phase += (current / previous).arg();
        previous = current;
        phases.push(phase);
    });
    // Away from the ends the steps are all dz.
    let (a, b) = (phases.len() / 4, 3 * phases.len() / 4);
    let rate = (phases[b] - phases[a]) / ((b - a) as f64 * settings.dz_um);
    let k0 = 2.0 * std::f64::consts::PI / 1.55;
    // The paraxial equation advances a mode of index n at k0 (n^2 - n0^2) / (2 n0).
    let n_bpm = (neff * neff + 2.0 * neff * rate / k0).sqrt();
    (
        n_bpm,
        overlap(&mode, &field).norm_sqr() / (mode.norm_sqr() * field.norm_sqr()),
    )
}

/// On the paper's grid the LP01 mode of the paper's single-mode core stays itself (an overlap of
/// at least 0.999 after 10 mm) and advances at the LP solver's effective index to the accuracy of
/// the grid's own mode, which converges at second order in the pitch: measured 4.1e-5 at 1 um,
/// where the 2.2 um core is 4.4 pixels across, and 7.1e-6 at 0.5 um.
#[test]
fn fundamental_mode_propagates_unchanged_at_its_effective_index() {
    let neff = lp01_fibre().guided_modes().unwrap()[0].effective_index;
    let (n_paper, overlap_paper) = propagate_lp01(&BpmSettings::default());
    assert!(overlap_paper >= 0.999, "overlap after 10 mm: {overlap_paper}");
    let error_1um = (n_paper - neff).abs();
    let fine = BpmSettings {
        dx_um: 0.5,
        width_um: 96.0,
        ..BpmSettings::default()
    };
    let (n_fine, _) = propagate_lp01(&fine);
    let error_half = (n_fine - neff).abs();
    println!("effective index error: {error_1um:e} at 1 um, {error_half:e} at 0.5 um");
    assert!(error_1um < 5e-5, "BPM {n_paper} vs LP solver {neff}");
    assert!(
        error_half < 1e-5 && error_half < error_1um / 3.0,
        "no second-order convergence: {error_1um:e} at 1 um, {error_half:e} at 0.5 um"
    );
}

/// Without absorbing layers the scheme is unitary: the power is kept to rounding, whatever the
/// field does (here a mode launched with a ragged phase, which radiates), after every step.
#[test]
fn power_is_conserved_to_rounding_without_absorbing_layers() {
    let settings = BpmSettings {
        pml_strength: 0.0,
        width_um: 128.0,
        ..BpmSettings::default()
    };
    let (mut prop, n2) = through(&settings, &straight_fibre(400.0, 2.2, 2000.0), N_CLAD);
    let mode = sampled(&lp01_fibre(), &lp01_fibre().guided_modes().unwrap()[0], prop.grid());
    let ragged: Vec<C64> = mode
        .to_complex()
        .iter()
        .enumerate()
        .map(|(i, z)| z * C64::from_polar(1.0, 0.3 * (i % 7) as f64))
        .collect();
    let mut field = Field::from_complex(mode.n, &ragged);
    let p0 = field.norm_sqr();
    let mut worst = 0.0f64;
    run(&mut prop, &n2, &mut field, 2000.0, 50.0, &mut |f| {
        worst = worst.max((f.norm_sqr() / p0 - 1.0).abs())
    });
    worst = worst.max((field.norm_sqr() / p0 - 1.0).abs());
    assert!(worst < 1e-12, "power changed by {worst:e}");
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
    let neff = lp01_fibre().guided_modes().unwrap()[0].effective_index;
    let (mut prop, n2) = through(&settings, &straight_fibre(400.0, 2.2, 22_000.0), neff);
    let mut field = sampled(&lp01_fibre(), &lp01_fibre().guided_modes().unwrap()[0], prop.grid());
    let (mut powers, mut z) = (Vec::new(), 0.0);
    let mesh = z_mesh_um(22_000.0, mesh_steps(22_000.0, dz_um));
    let mut k = 0;
    run(&mut prop, &n2, &mut field, 22_000.0, dz_um, &mut |f| {
        k += 1;
        z = mesh[k];
        if z > 12_000.0 {
            powers.push(f.norm_sqr());
        }
    });
    let p1 = powers[0];
    powers.iter().map(|p| (p / p1 - 1.0).abs()).fold(0.0, f64::max)
}

/// Power is conserved in a lossless guide away from the boundary, the scheme being unitary: over
/// 10 mm the guided mode sheds at most 1e-6 of its power at the default dz (the split's error,
/// second order: it falls with dz).
#[test]
fn guided_power_is_conserved_away_from_the_boundary() {
    let dz = BpmSettings::default().dz_um;
    let (at_default, at_half) = (guided_power_change(dz), guided_power_change(0.5 * dz));
    println!(
        "guided power changed by {at_default:e} over 10 mm at dz = {dz} um, {at_half:e} at {} um",
        0.5 * dz
    );
    assert!(
        at_default < 1e-6,
        "power changed by {at_default:e} over 10 mm at dz = {dz} um"
    );
    assert!(
        at_half < 0.5 * at_default,
        "no convergence: {at_default:e}, then {at_half:e}"
    );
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
    run(&mut prop, &n2, &mut field, 10_000.0, settings.dz_um, &mut |_| {});
    let left = field.norm_sqr() / p0;
    assert!(left < 1e-4, "power left in the window: {left:e}");
}

/// The phase, over `length_um`, of each guided LP mode (one orientation) of the paper's entrance
/// (the 18.5 um multimode core in the jacket, vestigial cores left out), launched together and
/// read by their overlaps, on a grid of `pitch_um` at steps of `dz_um`.
fn entrance_mode_phases(pitch_um: f64, dz_um: f64, length_um: f64) -> Vec<(String, f64, f64)> {
    let fibre = StepIndexFibre {
        core_radius_um: 18.5,
        core_index: N_CLAD,
        cladding_index: N_JACKET,
        wavelength_um: 1.55,
    };
    let geometry = LanternGeometry {
        cores: vec![Core {
            x_um: 0.0,
            y_um: 0.0,
            radius_um: 1e-6,
        }],
        ..straight_fibre(18.5, 1e-6, length_um)
    };
    let settings = BpmSettings {
        dx_um: pitch_um,
        dz_um,
        width_um: 96.0,
        ..BpmSettings::default()
    };
    let (mut prop, n2) = through(&settings, &geometry, N_CLAD);
    let modes: Vec<_> = fibre
        .guided_modes()
        .unwrap()
        .into_iter()
        .filter(|m| m.orientation != Orientation::Sin)
        .collect();
    let launched: Vec<Field> = modes.iter().map(|m| sampled(&fibre, m, prop.grid())).collect();
    let sum: Vec<C64> = (0..launched[0].re.len())
        .map(|p| launched.iter().map(|f| C64::new(f.re[p], 0.0)).sum())
        .collect();
    let mut field = Field::from_complex(prop.grid().nx, &sum);
    // Each mode's phase unwrapped step by step.
    let mut previous: Vec<C64> = launched.iter().map(|m| overlap(m, &field)).collect();
    let mut phases = vec![0.0; modes.len()];
    run(&mut prop, &n2, &mut field, length_um, dz_um, &mut |f| {
        for (k, m) in launched.iter().enumerate() {
            let current = overlap(m, f);
            phases[k] += (current / previous[k]).arg();
            previous[k] = current;
        }
    });
    for (k, m) in launched.iter().enumerate() {
        phases[k] += (overlap(m, &field) / previous[k]).arg();
    }
    let k0 = 2.0 * std::f64::consts::PI / 1.55;
    modes
        .iter()
        .zip(phases)
        .map(|(m, phase)| {
            let n = m.effective_index;
            // The paraxial propagation constant of the mode solver's effective index.
            let gamma = k0 * (n * n - N_CLAD * N_CLAD) / (2.0 * N_CLAD);
            (m.label(), gamma, phase - gamma * length_um)
        })
        .collect()
}

/// The diagnosed error, measured: each guided LP mode of the paper's entrance, over the paper's
/// 60 mm, against the mode solver's propagation constant. At the paper's dz = 50 um the
/// Crank-Nicolson step's phase error reaches tens of radians for the modes whose index is farthest
/// from the reference (the cladding's). Richardson's extrapolation of the phases (unwrapped step by
/// step here; the basis extrapolates each entrance-mode coefficient on the principal branch and
/// reports how far its phase moved) from 50 and 25 um still leaves more than a radian, its
/// fourth-order error; from the default's 25 and 12.5 um, less than 0.1 rad against the same
/// extrapolation from 12.5 and 6.25 um. What remains against the mode solver is the grid's own
/// dispersion, second order in the pitch (0.5 um here; the lantern's grid is 0.3 um at the
/// entrance).
#[test]
fn entrance_modes_keep_their_propagation_constants() {
    let length = 60_000.0;
    let dz = BpmSettings::default().dz_um;
    assert_eq!(dz, 25.0, "the table below is for the default dz");
    let phases = |dz: f64| entrance_mode_phases(0.5, dz, length);
    let (p50, p25, p12, p6) = (phases(50.0), phases(25.0), phases(12.5), phases(6.25));
    let extrapolated = |coarse: &[(String, f64, f64)], fine: &[(String, f64, f64)]| -> Vec<f64> {
        coarse.iter().zip(fine).map(|(c, f)| (4.0 * f.2 - c.2) / 3.0).collect()
    };
    let (at_50, default, reference) = (
        extrapolated(&p50, &p25),
        extrapolated(&p25, &p12),
        extrapolated(&p12, &p6),
    );
    let worst = |phases: &[f64]| -> f64 {
        phases
            .iter()
            .zip(&reference)
            .map(|(p, r)| (p - r).abs())
            .fold(0.0, f64::max)
    };
    println!(
        "mode | gamma (rad/um) | at 50 um | at 25 um | extrapolated 50/25 | 25/12.5 (default) | 12.5/6.25 um (rad)"
    );
    for (k, m) in p50.iter().enumerate() {
        println!(
            "{} | {:.5} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3}",
            m.0, m.1, m.2, p25[k].2, at_50[k], default[k], reference[k]
        );
    }
    let paper: Vec<f64> = p50.iter().map(|m| m.2).collect();
    let (worst_paper, worst_50, worst_default) = (worst(&paper), worst(&at_50), worst(&default));
    let worst_grid = reference.iter().fold(0.0f64, |a, r| a.max(r.abs()));
    println!(
        "worst phase error: {worst_paper:.3} rad at 50 um, {worst_50:.3} extrapolated from 50/25, \
         {worst_default:.4} from 25/12.5 (default); grid dispersion {worst_grid:.3}"
    );
    assert!(
        worst_paper > 5.0,
        "the paper's step should show its phase error: {worst_paper}"
    );
    assert!(
        worst_default < 0.1,
        "extrapolated phases off by {worst_default} rad at the default step"
    );
    assert!(
        worst_default < 0.1 * worst_50,
        "no fourth-order gain: {worst_50}, then {worst_default}"
    );
    assert!(worst_grid < 5.0, "grid dispersion {worst_grid} rad");
}
