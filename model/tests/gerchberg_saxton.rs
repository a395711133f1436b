//! Gerchberg-Saxton on the paper's ideal lantern: the vectorised plain iteration against a scalar
//! transcription of the paper's algorithm, and the accelerated solve against the plain
//! iteration's fixed point on random frames of the paper's draw.

use faer::Mat;
use faer::linalg::solvers::Solve;
use lantern_model::gerchberg_saxton::{GerchbergSaxton, GsAcceleration, GsSettings};
use lantern_model::ideal_lantern::IdealLanternSpec;
use lantern_model::{C64, Injection, LanternModel, LanternOptics};
use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};

fn paper_model() -> LanternModel {
    let lantern = IdealLanternSpec::default().build(1.55, 1).unwrap();
    let nolls: Vec<usize> = (2..=10).collect();
    LanternOptics::new(Injection::default(), &nolls, lantern.basis, lantern.propagation)
        .unwrap()
        .collapse()
        .unwrap()
}

/// The paper's draw: a uniform coefficient per mode, rescaled to an RMS uniform in [0, 1] rad.
fn paper_draw(rng: &mut StdRng, m: usize) -> Vec<f64> {
    let c: Vec<f64> = (0..m).map(|_| rng.random_range(-1.0..1.0)).collect();
    let rms = rng.random_range(0.0..1.0);
    let norm = c.iter().map(|v| v * v).sum::<f64>().sqrt();
    c.iter().map(|v| v * rms / norm).collect()
}

fn distance(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y).powi(2)).sum::<f64>().sqrt()
}

fn settings(max_iterations: usize, tolerance_rad: f64, acceleration: GsAcceleration) -> GsSettings {
    GsSettings {
        max_iterations,
        tolerance_rad,
        acceleration,
    }
}

/// `iterations` of the paper's algorithm from flat, one pixel and one port at a time with the
/// standard library's `atan2`, and the projection solved by faer.
fn scalar_gerchberg_saxton(model: &LanternModel, measured: &[f64], iterations: usize) -> Vec<f64> {
    let (n, m) = (model.n_ports(), model.n_modes());
    let pixels = model.pupil_pixels() * model.pupil_pixels();
    let (a, z, t) = (model.pupil_amplitude(), model.modes(), model.to_ports());
    let active: Vec<usize> = (0..pixels).filter(|&p| a[p] != 0.0).collect();
    let gram = Mat::<f64>::from_fn(m, m, |i, j| {
        active.iter().map(|&p| z[i * pixels + p] * z[j * pixels + p]).sum()
    });
    let llt = gram.llt(faer::Side::Lower).unwrap();
    let mut c = vec![0.0; m];
    for _ in 0..iterations {
        let u: Vec<C64> = active
            .iter()
            .map(|&p| C64::from_polar(1.0, (0..m).map(|i| c[i] * z[i * pixels + p]).sum()))
            .collect();
        let r: Vec<C64> = (0..n)
            .map(|row| {
                let v: C64 = active
                    .iter()
                    .zip(&u)
                    .map(|(&p, u)| t[row * pixels + p] * a[p] * u)
                    .sum();
                v * (measured[row].max(0.0).sqrt() / v.norm())
            })
            .collect();
        let projected = Mat::<f64>::from_fn(m, 1, |i, _| {
            active
                .iter()
                .zip(&u)
                .map(|(&p, u)| {
                    let w: C64 = (0..n).map(|row| (t[row * pixels + p] * a[p]).conj() * r[row]).sum();
                    let q = w * u.conj();
                    z[i * pixels + p] * q.im.atan2(q.re)
                })
                .sum()
        });
        let step = llt.solve(&projected);
        for (i, ci) in c.iter_mut().enumerate() {
            *ci += step[(i, 0)];
        }
    }
    c
}

#[test]
fn plain_iteration_is_the_papers_algorithm() {
    let model = paper_model();
    let mut rng = StdRng::seed_from_u64(5);
    let plain = GerchbergSaxton::new(&model, settings(12, 0.0, GsAcceleration::None), None).unwrap();
    for _ in 0..3 {
        let y = model.intensities(&paper_draw(&mut rng, 9));
        let fast = plain.solve_from(&[0.0; 9], &y);
        let reference = scalar_gerchberg_saxton(&model, &y, 12);
        assert_eq!(fast.iterations, 12);
        let error = distance(&fast.coefficients, &reference);
        assert!(error < 1e-11, "vectorised vs scalar: {error:e} rad");
    }
}

/// Anderson acceleration lands on a fixed point of the plain iteration, the one that the plain
/// iteration itself reaches (run here to a 1e-12 rad step) on all but rare frames, in a fraction of
/// the iterations. (Frames that took another fixed point: 1 of 1,200 of the paper's draw with
/// seeds 11 and 17, 2 of the 2,000 of `lantern analyze mixed`, each about 0.1 rad away.)
#[test]
fn accelerated_solve_reaches_the_plain_fixed_point() {
    let model = paper_model();
    let accelerated = GsSettings::default().acceleration;
    let plain_limit = GerchbergSaxton::new(&model, settings(20_000, 1e-12, GsAcceleration::None), None).unwrap();
    let fast_limit = GerchbergSaxton::new(&model, settings(200, 1e-12, accelerated), None).unwrap();
    let one_step = GerchbergSaxton::new(&model, settings(1, 0.0, GsAcceleration::None), None).unwrap();
    let plain = GerchbergSaxton::new(&model, settings(20_000, 1e-10, GsAcceleration::None), None).unwrap();
    let fast = GerchbergSaxton::new(&model, settings(100, 1e-10, accelerated), None).unwrap();
    let mut rng = StdRng::seed_from_u64(17);
    let frames = 16;
    let (mut plain_iterations, mut fast_iterations, mut elsewhere) = (0, 0, Vec::new());
    for frame in 0..frames {
        let y = model.intensities(&paper_draw(&mut rng, 9));
        let reference = plain_limit.solve_from(&[0.0; 9], &y);
        assert!(
            reference.iterations < 20_000,
            "frame {frame}: the plain iteration did not converge"
        );
        let solved = fast_limit.solve_from(&[0.0; 9], &y);
        assert!(
            solved.iterations < 200,
            "frame {frame}: the accelerated solve did not converge"
        );
        let step = distance(
            &one_step.solve_from(&solved.coefficients, &y).coefficients,
            &solved.coefficients,
        );
        assert!(
            step < 1e-11,
            "frame {frame}: a plain step of {step:e} rad from the accelerated solution"
        );
        if distance(&solved.coefficients, &reference.coefficients) > 1e-9 {
            elsewhere.push((frame, reference.iterations));
        }
        plain_iterations += plain.solve_from(&[0.0; 9], &y).iterations;
        fast_iterations += fast.solve_from(&[0.0; 9], &y).iterations;
    }
    assert!(
        elsewhere.len() <= 1,
        "(frame, plain iterations) off the plain fixed point: {elsewhere:?}"
    );
    let (plain_mean, fast_mean) = (
        plain_iterations as f64 / frames as f64,
        fast_iterations as f64 / frames as f64,
    );
    assert!(
        fast_mean < 0.4 * plain_mean,
        "mean iterations to a 1e-10 rad step: accelerated {fast_mean}, plain {plain_mean}"
    );
}
