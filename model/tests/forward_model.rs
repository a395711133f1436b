//! The lantern forward model: collapsed against the physical chain, conservation laws, and every
//! derivative against central finite differences.

use lantern_model::ideal_lantern::IdealLanternSpec;
use lantern_model::model_file::{load_model, save_model};
use lantern_model::{C64, Injection, LanternModel, LanternOptics};

fn paper_optics(seed: u64) -> LanternOptics {
    let injection = Injection::default();
    let lantern = IdealLanternSpec::default()
        .build(injection.wavelength_m * 1e6, seed)
        .unwrap();
    let nolls: Vec<usize> = (2..=10).collect();
    LanternOptics::new(injection, &nolls, lantern.basis, lantern.propagation).unwrap()
}

fn coefficients(seed: u64, m: usize, rms: f64) -> Vec<f64> {
    (0..m)
        .map(|i| rms * ((i as f64 + 1.0) * (seed as f64 * 3.7 + 1.3)).sin())
        .collect()
}

fn max_abs(v: &[f64]) -> f64 {
    v.iter().fold(0.0, |a, b| a.max(b.abs()))
}

#[test]
fn collapsed_model_equals_the_physical_chain() {
    let optics = paper_optics(3);
    let model = optics.collapse().unwrap();
    for seed in 0..4 {
        let c = coefficients(seed, 9, 0.4);
        let chain = optics.intensities(&c);
        let fast = model.intensities(&c);
        let err = chain.iter().zip(&fast).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
        assert!(err < 1e-12 * max_abs(&chain), "seed {seed}: {err:e}");
    }
}

#[test]
fn unitary_propagation_conserves_the_coupled_power() {
    let optics = paper_optics(5);
    let model = optics.collapse().unwrap();
    let c = coefficients(1, 9, 0.7);
    let f = model.basis_coordinates(&c);
    let in_basis: f64 = f.iter().map(|z| z.norm_sqr()).sum();
    let in_ports: f64 = model.intensities(&c).iter().sum();
    assert!((in_basis - in_ports).abs() < 1e-13);
    // Bessel's inequality: an orthonormal basis never holds more than the incident power, and
    // the paper's f/6.5 injection couples most of the flat PSF.
    let throughput = model.flat_throughput();
    assert!(throughput < 1.0 && throughput > 0.8, "{throughput}");
}

fn relative_error(a: &[f64], b: &[f64]) -> f64 {
    let scale = max_abs(b).max(1e-300);
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max) / scale
}

#[test]
fn jacobian_matches_central_differences() {
    let model = paper_optics(7).collapse().unwrap();
    let (n, m) = (model.n_ports(), model.n_modes());
    for (seed, rms) in [(0, 0.0), (1, 0.3), (2, 1.0)] {
        let c = coefficients(seed, m, rms);
        let (y, j) = model.jacobian(&c);
        assert_eq!(y, model.intensities(&c));
        let h = 1e-5;
        let mut fd = vec![0.0; n * m];
        for k in 0..m {
            let mut plus = c.clone();
            plus[k] += h;
            let mut minus = c.clone();
            minus[k] -= h;
            let (yp, ym) = (model.intensities(&plus), model.intensities(&minus));
            for i in 0..n {
                fd[i * m + k] = (yp[i] - ym[i]) / (2.0 * h);
            }
        }
        let err = relative_error(&j, &fd);
        assert!(err < 1e-6, "rms {rms}: relative error {err:e}");
    }
}

/// The Jacobian read from a workspace's last forward pass is the one at that pass's coefficients,
/// also after the workspace has served other points.
#[test]
fn jacobian_at_the_workspace_is_the_jacobian_at_its_last_evaluation() {
    let model = paper_optics(7).collapse().unwrap();
    let (n, m) = (model.n_ports(), model.n_modes());
    let mut ws = model.workspace();
    let (mut y, mut j) = (vec![0.0; n], vec![0.0; n * m]);
    for (seed, rms) in [(1, 0.3), (2, 1.0), (3, 0.05)] {
        let c = coefficients(seed, m, rms);
        let mut intensities = vec![0.0; n];
        model.jacobian_into(&coefficients(seed + 10, m, 0.7), &mut y, &mut j, &mut ws);
        model.intensities_into(&c, &mut intensities, &mut ws);
        model.jacobian_at_workspace(&ws, &mut y, &mut j);
        let (want_y, want_j) = model.jacobian(&c);
        assert_eq!(y, want_y);
        assert_eq!(y, intensities);
        assert_eq!(j, want_j, "rms {rms}");
    }
}

#[test]
fn gradient_and_products_agree_with_the_jacobian() {
    let model = paper_optics(11).collapse().unwrap();
    let (n, m) = (model.n_ports(), model.n_modes());
    let c = coefficients(4, m, 0.5);
    let truth = coefficients(9, m, 0.5);
    let measured = model.intensities(&truth);
    let weights: Vec<f64> = (0..n).map(|i| 1.0 + 0.1 * i as f64).collect();
    let (y, j) = model.jacobian(&c);
    let q: Vec<f64> = (0..n).map(|i| weights[i] * (y[i] - measured[i])).collect();
    let jt_q: Vec<f64> = (0..m).map(|k| (0..n).map(|i| j[i * m + k] * q[i]).sum()).collect();
    let (misfit, gradient) = model.misfit_gradient(&c, &measured, &weights, &mut model.workspace());
    assert!(relative_error(&gradient, &jt_q) < 1e-12);
    let want_misfit: f64 = (0..n).map(|i| 0.5 * weights[i] * (y[i] - measured[i]).powi(2)).sum();
    assert!((misfit - want_misfit).abs() < 1e-14 * want_misfit);
    // The misfit's gradient by finite differences, independently of J.
    let h = 1e-6;
    let chi = |c: &[f64]| -> f64 {
        let y = model.intensities(c);
        (0..n).map(|i| 0.5 * weights[i] * (y[i] - measured[i]).powi(2)).sum()
    };
    let fd: Vec<f64> = (0..m)
        .map(|k| {
            let (mut p, mut mi) = (c.clone(), c.clone());
            p[k] += h;
            mi[k] -= h;
            (chi(&p) - chi(&mi)) / (2.0 * h)
        })
        .collect();
    assert!(relative_error(&gradient, &fd) < 1e-6);
    let delta = coefficients(2, m, 1.0);
    let (_, jd) = model.jacobian_times(&c, &delta);
    let want: Vec<f64> = (0..n).map(|i| (0..m).map(|k| j[i * m + k] * delta[k]).sum()).collect();
    assert!(relative_error(&jd, &want) < 1e-12);
    let (_, normal) = model.gauss_newton(&c, &weights);
    for a in 0..m {
        for b in 0..m {
            let want: f64 = (0..n).map(|i| weights[i] * j[i * m + a] * j[i * m + b]).sum();
            assert!((normal[a * m + b] - want).abs() < 1e-12 * want.abs().max(1e-9));
            assert_eq!(normal[a * m + b], normal[b * m + a]);
        }
    }
}

#[test]
fn propagation_derivative_matches_central_differences() {
    let model = paper_optics(13).collapse().unwrap();
    let n = model.n_ports();
    let c = coefficients(6, model.n_modes(), 0.6);
    let (y, g) = model.propagation_gradient(&c);
    assert!(relative_error(&y, &model.intensities(&c)) < 1e-13);
    let h = 1e-6;
    let mut worst: f64 = 0.0;
    let scale = g.iter().map(|z| z.re.abs().max(z.im.abs())).fold(0.0, f64::max);
    for idx in [0, 7, n + 3, 5 * n + 18, n * n - 1] {
        let p = idx / n;
        for (dir, want) in [(C64::new(h, 0.0), g[idx].re), (C64::new(0.0, h), g[idx].im)] {
            let mut a_plus = model.propagation().to_vec();
            a_plus[idx] += dir;
            let mut a_minus = model.propagation().to_vec();
            a_minus[idx] -= dir;
            let yp = model.with_propagation(a_plus).unwrap().intensities(&c)[p];
            let ym = model.with_propagation(a_minus).unwrap().intensities(&c)[p];
            worst = worst.max(((yp - ym) / (2.0 * h) - want).abs() / scale);
        }
    }
    assert!(worst < 1e-6, "{worst:e}");
}

#[test]
fn model_file_round_trips_exactly() {
    let model = paper_optics(17).collapse().unwrap();
    let dir = std::env::temp_dir().join(format!("lantern-model-rt-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("m.npz");
    save_model(&model, &path).unwrap();
    let back: LanternModel = load_model(&path).unwrap();
    assert_eq!(back.n_ports(), 19);
    assert_eq!(back.n_modes(), 9);
    assert_eq!(back.pupil_pixels(), 60);
    assert_eq!(back.wavelength_m(), Some(1.55e-6));
    let c = coefficients(3, 9, 0.5);
    assert!(relative_error(&back.intensities(&c), &model.intensities(&c)) < 1e-14);
    std::fs::remove_dir_all(&dir).unwrap();
}

/// The twin image flips the even Zernikes (Noll 4, 5, 6: n = 2) and keeps the odd ones (n = 1, 3).
#[test]
fn twin_image_signs_follow_zernike_parity() {
    let model = paper_optics(2).collapse().unwrap();
    let signs = lantern_model::gradient_retrieval::twin_signs(&model);
    assert_eq!(signs, vec![1.0, 1.0, -1.0, -1.0, -1.0, 1.0, 1.0, 1.0, 1.0]);
    // And the intensities of a twin pair differ: the lantern breaks the symmetry.
    let c = coefficients(3, 9, 0.5);
    let twin: Vec<f64> = c.iter().zip(&signs).map(|(a, s)| a * s).collect();
    let difference = relative_error(&model.intensities(&twin), &model.intensities(&c));
    assert!(difference > 1e-3, "{difference}");
}
