//! End to end: `lantern calib solve` recovers a known A, `plan -> simulate -> fit` returns the
//! ideal lantern (its fitted model predicts the truth's intensities), malformed files are refused
//! with one line and nothing written.

mod common;

use std::path::Path;

use common::{assert_refused, lantern, scratch, write_f64, write_npy};
use num_complex::Complex64 as C64;

fn read<T: npyz::Deserialize>(path: &Path) -> Vec<T> {
    common::read_npy(path).1
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// A seeded `N x N` matrix and `Q` probes (basis probes first), and `|A f|^2` from them.
fn problem(n: usize, q: usize) -> (Vec<C64>, Vec<C64>, Vec<f64>) {
    use rand::SeedableRng;
    use rand_distr::{Distribution, StandardNormal};
    let mut rng = rand::rngs::StdRng::seed_from_u64(9);
    let mut normal = || -> f64 { StandardNormal.sample(&mut rng) };
    let a: Vec<C64> = (0..n * n).map(|_| C64::new(normal(), normal())).collect();
    let f: Vec<C64> = (0..q * n)
        .map(|i| {
            let (j, k) = (i / n, i % n);
            if j < n {
                C64::new(if j == k { 1.0 } else { 0.0 }, 0.0)
            } else {
                C64::new(normal() + if k == 0 { 2.0 } else { 0.0 }, normal())
            }
        })
        .collect();
    let y: Vec<f64> = (0..q * n)
        .map(|i| {
            let (j, p) = (i / n, i % n);
            (0..n).map(|k| a[p * n + k] * f[j * n + k]).sum::<C64>().norm_sqr()
        })
        .collect();
    (a, f, y)
}

/// `||A - B D|| / ||B||` with the best phase per row.
fn row_aligned_error(estimate: &[C64], truth: &[C64], n: usize) -> f64 {
    let mut d = 0.0;
    for (e, t) in estimate.chunks(n).zip(truth.chunks(n)) {
        let o: C64 = e.iter().zip(t).map(|(e, t)| e.conj() * t).sum();
        let ph = o / o.norm();
        d += e.iter().zip(t).map(|(e, t)| (e * ph - t).norm_sqr()).sum::<f64>();
    }
    (d / truth.iter().map(|z| z.norm_sqr()).sum::<f64>()).sqrt()
}

fn solve(dir: &Path, fields: &Path, y: &Path, method: &str) -> std::process::Output {
    lantern(&[
        "calib",
        "solve",
        "--fields",
        s(fields),
        "--intensities",
        s(y),
        "--out",
        s(&dir.join("A.npy")),
        "--method",
        method,
    ])
}

#[test]
fn solve_recovers_a_known_matrix_with_every_method() {
    let dir = scratch("calib-solve");
    let n = 5;
    let (a, f, y) = problem(n, n * n + 3);
    let (fp, yp) = (dir.join("f.npy"), dir.join("y.npy"));
    write_npy(&fp, &[(n * n + 3) as u64, n as u64], &f);
    write_f64(&yp, &[(n * n + 3) as u64, n as u64], &y);
    for method in ["paper", "cone", "lifted"] {
        let out = solve(&dir, &fp, &yp, method);
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        let fitted: Vec<C64> = read(&dir.join("A.npy"));
        let error = row_aligned_error(&fitted, &a, n);
        assert!(error <= 1e-9, "{method}: {error:e}");
        let sigma: Vec<f64> = read(&dir.join("A_sigma.npy"));
        assert_eq!(sigma.len(), n * n);
    }
}

/// What is wrong, how to write the bad file, what the error must name.
type Case<'a> = (&'a str, Box<dyn Fn() + 'a>, Vec<&'a str>);

#[test]
fn malformed_probe_files_are_refused() {
    let dir = scratch("calib-refuse");
    let n = 4;
    let q = n * n;
    let (_, f, y) = problem(n, q);
    let (fp, yp) = (dir.join("f.npy"), dir.join("y.npy"));
    write_npy(&fp, &[q as u64, n as u64], &f);
    write_f64(&yp, &[q as u64, n as u64], &y);
    let out_file = dir.join("A.npy");
    let cases: Vec<Case> = vec![
        (
            "fields as float64",
            Box::new(|| write_f64(&dir.join("bad.npy"), &[q as u64, n as u64], &y)),
            vec!["bad.npy", "fields", "dtype"],
        ),
        (
            "intensities of the wrong shape",
            Box::new(|| write_f64(&dir.join("bad.npy"), &[q as u64, n as u64 - 1], &y[..q * (n - 1)])),
            vec!["bad.npy", "intensities", "[16, 4]"],
        ),
        (
            "a NaN intensity",
            Box::new(|| {
                let mut bad = y.clone();
                bad[7] = f64::NAN;
                write_f64(&dir.join("bad.npy"), &[q as u64, n as u64], &bad)
            }),
            vec!["bad.npy", "intensities", "non-finite", "7"],
        ),
    ];
    for (what, write, needles) in cases {
        write();
        let bad = dir.join("bad.npy");
        let (fields, intensities) = if what.starts_with("fields") {
            (&bad, &yp)
        } else {
            (&fp, &bad)
        };
        assert_refused(&solve(&dir, fields, intensities, "lifted"), &needles);
        assert!(!out_file.exists(), "{what}: nothing written");
    }
    // Fewer probes than unknowns.
    let (_, f, y) = problem(n, q - 1);
    write_npy(&dir.join("f15.npy"), &[q as u64 - 1, n as u64], &f);
    write_f64(&dir.join("y15.npy"), &[q as u64 - 1, n as u64], &y);
    let out = solve(&dir, &dir.join("f15.npy"), &dir.join("y15.npy"), "lifted");
    assert_refused(&out, &["y15.npy", "15 probes", "16"]);
    // Probes that are all the same field: rank deficient.
    write_npy(&fp, &[q as u64, n as u64], &vec![C64::new(1.0, 0.5); q * n]);
    assert_refused(&solve(&dir, &fp, &yp, "lifted"), &["rank deficient"]);
    // The paper's solver without basis probes.
    let (_, f, y) = problem(n, q + n);
    write_npy(&fp, &[q as u64, n as u64], &f[n * n..]);
    write_f64(&yp, &[q as u64, n as u64], &y[n * n..]);
    assert_refused(&solve(&dir, &fp, &yp, "paper"), &["basis probe", "lifted"]);
    let out = lantern(&[
        "calib",
        "solve",
        "--fields",
        s(&fp),
        "--intensities",
        s(&yp),
        "--out",
        s(&out_file),
        "--method",
        "best",
    ]);
    assert_eq!(out.status.code(), Some(2), "clap refuses an unknown method");
    assert!(!out_file.exists());
}

#[test]
fn plan_simulate_fit_returns_the_ideal_lantern() {
    let dir = scratch("calib-chain");
    let model = dir.join("m.npz");
    let built = lantern(&[
        "model",
        "build",
        "--pupil-pixels",
        "24",
        "--modes",
        "18",
        "--out",
        s(&model),
    ]);
    assert!(built.status.success(), "{}", String::from_utf8_lossy(&built.stderr));
    let plan = dir.join("plan");
    let planned = lantern(&[
        "calib",
        "plan",
        "--model",
        s(&model),
        "--queries",
        "380",
        "--seed",
        "3",
        "--out",
        s(&plan),
    ]);
    assert!(planned.status.success(), "{}", String::from_utf8_lossy(&planned.stderr));
    let y = dir.join("y.npy");
    let simulated = lantern(&[
        "calib",
        "simulate",
        "--plan",
        s(&plan),
        "--lantern",
        s(&model),
        "--out",
        s(&y),
    ]);
    assert!(
        simulated.status.success(),
        "{}",
        String::from_utf8_lossy(&simulated.stderr)
    );
    let fitted = dir.join("fitted.npz");
    let fit = lantern(&[
        "calib",
        "fit",
        "--plan",
        s(&plan),
        "--intensities",
        s(&y),
        "--out",
        s(&dir.join("A.npy")),
        "--model-out",
        s(&fitted),
    ]);
    assert!(fit.status.success(), "{}", String::from_utf8_lossy(&fit.stderr));
    // The fitted model and the truth give the same intensities on new aberrations.
    let c: Vec<f64> = (0..4 * 18).map(|i| 0.4 * ((i as f64) * 0.91).sin()).collect();
    let cp = dir.join("c.npy");
    write_f64(&cp, &[4, 18], &c);
    let mut intensities = Vec::new();
    for (m, name) in [(&model, "y_truth.npy"), (&fitted, "y_fit.npy")] {
        let out = dir.join(name);
        let eval = lantern(&[
            "model",
            "eval",
            "--model",
            s(m),
            "--coefficients",
            s(&cp),
            "--out",
            s(&out),
        ]);
        assert!(eval.status.success(), "{}", String::from_utf8_lossy(&eval.stderr));
        intensities.push(read::<f64>(&out));
    }
    let scale: f64 = intensities[0].iter().sum::<f64>();
    for (t, f) in intensities[0].iter().zip(&intensities[1]) {
        assert!((t - f).abs() <= 1e-9 * scale, "{t} vs {f}");
    }
    // A model without the N - 1 modes of the fitting basis is refused, nothing written.
    let m9 = dir.join("m9.npz");
    assert!(
        lantern(&["model", "build", "--pupil-pixels", "24", "--out", s(&m9)])
            .status
            .success()
    );
    let refused = lantern(&[
        "calib",
        "plan",
        "--model",
        s(&m9),
        "--queries",
        "380",
        "--out",
        s(&dir.join("p9")),
    ]);
    assert_refused(&refused, &["m9.npz", "9 modes", "18"]);
    assert!(!dir.join("p9").exists());
    // Intensities of another plan's length are refused.
    write_f64(&dir.join("short.npy"), &[361, 19], &vec![0.01; 361 * 19]);
    let short = lantern(&[
        "calib",
        "fit",
        "--plan",
        s(&plan),
        "--intensities",
        s(&dir.join("short.npy")),
        "--out",
        s(&dir.join("B.npy")),
    ]);
    assert_refused(&short, &["short.npy", "intensities", "[380, 19]"]);
}
