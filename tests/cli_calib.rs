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
        let (shape, _) = common::read_npy::<f64>(&dir.join("A_covariance.npy"));
        assert_eq!(shape, vec![n as u64, 2 * n as u64, 2 * n as u64]);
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
            "intensities of another number of probes",
            Box::new(|| write_f64(&dir.join("bad.npy"), &[q as u64 - 1, n as u64], &y[..(q - 1) * n])),
            vec!["bad.npy", "intensities", "[16, N]"],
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
    // Fewer probes than the 2K reals of a row, and than the paper's K^2.
    let (_, f, y) = problem(n, 2 * n - 1);
    write_npy(&dir.join("f7.npy"), &[2 * n as u64 - 1, n as u64], &f);
    write_f64(&dir.join("y7.npy"), &[2 * n as u64 - 1, n as u64], &y);
    let out = solve(&dir, &dir.join("f7.npy"), &dir.join("y7.npy"), "lifted");
    assert_refused(&out, &["y7.npy", "7 probes", "8"]);
    let (_, f, y) = problem(n, q - 1);
    write_npy(&dir.join("f15.npy"), &[q as u64 - 1, n as u64], &f);
    write_f64(&dir.join("y15.npy"), &[q as u64 - 1, n as u64], &y);
    let out = solve(&dir, &dir.join("f15.npy"), &dir.join("y15.npy"), "paper");
    assert_refused(&out, &["y15.npy", "15 probes", "16", "cross-term"]);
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

fn succeeds(out: std::process::Output) -> String {
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// `plan` (with `extra` arguments) -> `simulate` -> `fit --model-out` on `model`; the fitted
/// model's and the truth's intensities on new aberrations, and the plan's summary.
/// `lantern calib simulate` of `plan` on `model` into `y`.
fn simulate(plan: &Path, model: &Path, y: &Path, extra: &[&str]) {
    let mut args = vec![
        "calib",
        "simulate",
        "--plan",
        s(plan),
        "--lantern",
        s(model),
        "--out",
        s(y),
    ];
    args.extend(extra);
    succeeds(lantern(&args));
}

/// `lantern calib fit` of `plan` to the intensities `y`, `A` written to `a`.
fn fit(plan: &Path, y: &Path, a: &Path, extra: &[&str]) {
    let mut args = vec!["calib", "fit", "--plan", s(plan), "--intensities", s(y), "--out", s(a)];
    args.extend(extra);
    succeeds(lantern(&args));
}

fn chain(
    dir: &Path,
    model: &Path,
    name: &str,
    queries: &str,
    extra: &[&str],
) -> (Vec<f64>, Vec<f64>, serde_json::Value) {
    let plan = dir.join(format!("plan-{name}"));
    let mut args = vec![
        "calib",
        "plan",
        "--model",
        s(model),
        "--queries",
        queries,
        "--seed",
        "3",
        "--out",
        s(&plan),
    ];
    args.extend(extra);
    succeeds(lantern(&args));
    let y = dir.join(format!("y-{name}.npy"));
    simulate(&plan, model, &y, &[]);
    let fitted = dir.join(format!("fitted-{name}.npz"));
    let a = dir.join(format!("A-{name}.npy"));
    fit(&plan, &y, &a, &["--model-out", s(&fitted)]);
    let c: Vec<f64> = (0..4 * 18).map(|i| 0.4 * ((i as f64) * 0.91).sin()).collect();
    let cp = dir.join("c.npy");
    write_f64(&cp, &[4, 18], &c);
    let mut intensities = Vec::new();
    for (m, file) in [
        (model, format!("y-truth-{name}.npy")),
        (&fitted, format!("y-fit-{name}.npy")),
    ] {
        let out = dir.join(file);
        succeeds(lantern(&[
            "model",
            "eval",
            "--model",
            s(m),
            "--coefficients",
            s(&cp),
            "--out",
            s(&out),
        ]));
        intensities.push(read::<f64>(&out));
    }
    let summary = serde_json::from_str(&std::fs::read_to_string(plan.join("plan.json")).unwrap()).unwrap();
    let fitted_y = intensities.pop().unwrap();
    (intensities.pop().unwrap(), fitted_y, summary)
}

#[test]
fn plan_simulate_fit_returns_the_ideal_lantern() {
    let dir = scratch("calib-chain");
    let model = dir.join("m.npz");
    succeeds(lantern(&[
        "model",
        "build",
        "--pupil-pixels",
        "24",
        "--modes",
        "18",
        "--out",
        s(&model),
    ]));
    // The paper's square basis, and the default entrance basis (19 x 50): both give the ideal
    // lantern's intensities on new aberrations, noise free.
    for (name, queries, extra, elements, tolerance) in [
        ("model", "380", vec!["--basis", "model"], 19, 1e-9),
        ("entrance", "300", vec![], 50, 1e-7),
    ] {
        let (truth, fitted, summary) = chain(&dir, &model, name, queries, &extra);
        assert_eq!(summary["elements"], elements, "{name}");
        assert_eq!(summary["basis"]["kind"], name);
        let scale: f64 = truth.iter().sum::<f64>();
        for (t, f) in truth.iter().zip(&fitted) {
            assert!((t - f).abs() <= tolerance * scale, "{name}: {t} vs {f}");
        }
        if name == "entrance" {
            assert_eq!(summary["basis"]["guided_modes"], 23);
            assert_eq!(summary["basis"]["labels"][0], "LP01");
        }
    }
    // The ideal lantern's ports lie in the span of the entrance's guided modes (and of the square
    // basis's, which are the model's own here), so both fits also predict screens with content
    // beyond the 18 probed modes (0.3 rad RMS over Noll 20..40).
    for name in ["entrance", "model"] {
        let json = dir.join(format!("compare-{name}.json"));
        let printed = succeeds(lantern(&[
            "model",
            "compare",
            "--model",
            s(&dir.join(format!("fitted-{name}.npz"))),
            "--reference",
            s(&model),
            "--screens",
            "20",
            "--higher-order-rms-rad",
            "0.3",
            "--higher-order-noll",
            "40",
            "--json",
            s(&json),
        ]));
        assert!(printed.contains("plus 0.3 rad RMS up to Noll 40"), "{printed}");
        let c: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
        let worst = c["intensity_max"].as_f64().unwrap();
        assert!(worst <= 1e-6, "{name}: {worst:e}");
    }
    // Photon noise: the fit weighted by the counts' variance says so.
    let plan = dir.join("plan-entrance");
    let y = dir.join("y-photons.npy");
    simulate(&plan, &model, &y, &["--photons", "1e5"]);
    let a = dir.join("A-photons.npy");
    fit(&plan, &y, &a, &["--photons", "1e5"]);
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("A-photons.json")).unwrap()).unwrap();
    assert!(
        json["noise_model"]
            .as_str()
            .unwrap()
            .contains("Poisson, 100000 photons"),
        "{json}"
    );
    let chi2 = json["reduced_chi_square_per_port"].as_array().unwrap();
    assert!(
        chi2.iter().all(|v| (0.7..1.4).contains(&v.as_f64().unwrap())),
        "{chi2:?}"
    );
    // A model without the N - 1 modes of the fitting basis is refused, nothing written.
    let m9 = dir.join("m9.npz");
    succeeds(lantern(&["model", "build", "--pupil-pixels", "24", "--out", s(&m9)]));
    for basis in ["entrance", "model"] {
        let refused = lantern(&[
            "calib",
            "plan",
            "--model",
            s(&m9),
            "--queries",
            "380",
            "--basis",
            basis,
            "--out",
            s(&dir.join("p9")),
        ]);
        assert_refused(&refused, &["m9.npz", "9 modes", "18"]);
        assert!(!dir.join("p9").exists());
    }
    // Too few probes for the entrance basis's 2K reals a row.
    let refused = lantern(&[
        "calib",
        "plan",
        "--model",
        s(&model),
        "--queries",
        "60",
        "--out",
        s(&dir.join("p60")),
    ]);
    assert_refused(&refused, &["m.npz", "60 probes", "50", "100"]);
    // Intensities of another plan's length are refused.
    write_f64(&dir.join("short.npy"), &[361, 19], &vec![0.01; 361 * 19]);
    let short = lantern(&[
        "calib",
        "fit",
        "--plan",
        s(&dir.join("plan-model")),
        "--intensities",
        s(&dir.join("short.npy")),
        "--out",
        s(&dir.join("B.npy")),
    ]);
    assert_refused(&short, &["short.npy", "intensities", "[380, N]"]);
}
