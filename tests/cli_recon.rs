//! End to end: `lantern recon` recovers the coefficients that made the intensities, and
//! `lantern analyze mixed` writes its table and plot.

mod common;

use common::{assert_refused, build_model, lantern, scratch, write_f64};
use npyz::NpyFile;

/// `lantern recon` with `method` on a model, intensities and output path.
fn recon(model: &std::path::Path, method: &str, intensities: &str, out: &str) -> std::process::Output {
    lantern(&[
        "recon",
        "--model",
        model.to_str().unwrap(),
        "--method",
        method,
        "--intensities",
        intensities,
        "--out",
        out,
    ])
}

#[test]
fn recon_recovers_what_eval_made() {
    let dir = scratch("recon");
    let model = build_model(&dir, 32);
    let truth: Vec<f64> = (0..3 * 9).map(|i| 0.25 * ((i as f64) * 1.37).sin()).collect();
    let c = dir.join("c.npy");
    write_f64(&c, &[3, 9], &truth);
    let y = dir.join("y.npy");
    assert!(
        lantern(&[
            "model",
            "eval",
            "--model",
            model.to_str().unwrap(),
            "--coefficients",
            c.to_str().unwrap(),
            "--out",
            y.to_str().unwrap()
        ])
        .status
        .success()
    );
    // The linear estimate is only first-order right at 0.25 rad: the CLI must give exactly the
    // library's; the gradient solver must give the truth.
    let lantern_model = lantern_model::model_file::load_model(&model).unwrap();
    let linear = lantern_calib::LinearReconstructor::calibrate(
        &lantern_model,
        0.01,
        lantern_calib::Regularisation::Cutoff { fraction: 1e-3 },
    )
    .unwrap();
    let frames: Vec<f64> = NpyFile::new(std::fs::File::open(&y).unwrap())
        .unwrap()
        .into_vec()
        .unwrap();
    let linear_truth = lantern_model::Reconstructor::reconstruct_batch(&linear, &frames).unwrap();
    for (method, expected, tolerance) in [("gradient", &truth, 1e-8), ("linear", &linear_truth, 1e-12)] {
        let out = dir.join(format!("{method}.npy"));
        let run = recon(&model, method, y.to_str().unwrap(), out.to_str().unwrap());
        assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
        let npy = NpyFile::new(std::fs::File::open(&out).unwrap()).unwrap();
        assert_eq!(npy.shape(), &[3, 9]);
        let got: Vec<f64> = npy.into_vec().unwrap();
        let worst = got.iter().zip(expected).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
        assert!(worst < tolerance, "{method}: worst coefficient error {worst:e}");
    }
    // Gerchberg-Saxton through the CLI: right shape, and closer to the truth than flat.
    let gs = dir.join("gs.npy");
    let run = recon(&model, "gs", y.to_str().unwrap(), gs.to_str().unwrap());
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    let got: Vec<f64> = NpyFile::new(std::fs::File::open(&gs).unwrap())
        .unwrap()
        .into_vec()
        .unwrap();
    let error: f64 = got.iter().zip(&truth).map(|(a, b)| (a - b).powi(2)).sum();
    assert!(
        error < 0.5 * truth.iter().map(|t| t * t).sum::<f64>(),
        "GS error {error}"
    );
    // By default it is the library's solver with its default settings, started from the linear
    // estimate.
    use lantern_model::gerchberg_saxton::{GerchbergSaxton, GsAcceleration, GsSettings};
    let from_linear = GerchbergSaxton::new(&lantern_model, GsSettings::default(), Some(&linear)).unwrap();
    assert_eq!(
        got,
        lantern_model::Reconstructor::reconstruct_batch(&from_linear, &frames).unwrap()
    );
    // `--gs-acceleration none --gs-start flat` is the library's plain iteration from flat, with
    // the given limits.
    let plain = dir.join("gs_plain.npy");
    let run = lantern(&[
        "recon",
        "--model",
        model.to_str().unwrap(),
        "--method",
        "gs",
        "--gs-acceleration",
        "none",
        "--gs-iterations",
        "30",
        "--gs-start",
        "flat",
        "--intensities",
        y.to_str().unwrap(),
        "--out",
        plain.to_str().unwrap(),
    ]);
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    let got: Vec<f64> = NpyFile::new(std::fs::File::open(&plain).unwrap())
        .unwrap()
        .into_vec()
        .unwrap();
    let settings = GsSettings {
        max_iterations: 30,
        acceleration: GsAcceleration::None,
        ..GsSettings::default()
    };
    let library = GerchbergSaxton::new(&lantern_model, settings, None).unwrap();
    let expected = lantern_model::Reconstructor::reconstruct_batch(&library, &frames).unwrap();
    assert_eq!(got, expected);
    let wrong = dir.join("wrong.npy");
    write_f64(&wrong, &[2, 18], &[0.01; 36]);
    assert_refused(
        &recon(
            &model,
            "linear",
            wrong.to_str().unwrap(),
            dir.join("o.npy").to_str().unwrap(),
        ),
        &["wrong.npy", "intensities", "[S, 19]"],
    );
    for cutoff in ["-0.1", "NaN", "1"] {
        let mut args = vec!["recon", "--model", model.to_str().unwrap(), "--method", "linear"];
        args.extend(["--intensities", y.to_str().unwrap(), "--out", plain.to_str().unwrap()]);
        let flag = format!("--svd-cutoff={cutoff}");
        args.push(&flag);
        assert_refused(&lantern(&args), &["singular-value cutoff", cutoff, "[0, 1)"]);
    }
    let study = dir.join("study");
    let run = lantern(&[
        "analyze",
        "mixed",
        "--model",
        model.to_str().unwrap(),
        "--samples",
        "60",
        "--out",
        study.to_str().unwrap(),
    ]);
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    let csv = std::fs::read_to_string(study.join("mixed.csv")).unwrap();
    assert!(csv.lines().any(|l| l.starts_with("gradient,")) && csv.lines().any(|l| l.starts_with("linear,")));
    assert!(std::fs::metadata(study.join("mixed.png")).unwrap().len() > 1000);
    let sweep = dir.join("sweep");
    let run = lantern(&[
        "analyze",
        "linearity",
        "--model",
        model.to_str().unwrap(),
        "--steps",
        "5",
        "--out",
        sweep.to_str().unwrap(),
    ]);
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    let csv = std::fs::read_to_string(sweep.join("linearity.csv")).unwrap();
    assert_eq!(
        csv.lines().count(),
        1 + 3 * 9 * 5,
        "header + methods x modes x amplitudes"
    );
    // Gradient retrieval is exact on each sweep point: recovered = injected.
    for line in csv.lines().filter(|l| l.starts_with("gradient,")) {
        let f: Vec<f64> = line.split(',').skip(1).map(|v| v.parse().unwrap()).collect();
        let (mode, injected) = (f[0] as usize, f[1]);
        for (k, value) in f[2..].iter().enumerate() {
            let want = if k == mode { injected } else { 0.0 };
            assert!((value - want).abs() < 1e-6, "{line}");
        }
    }
    for method in ["linear", "gs", "gradient"] {
        assert!(
            std::fs::metadata(sweep.join(format!("linearity_{method}.png")))
                .unwrap()
                .len()
                > 1000
        );
    }
    std::fs::remove_dir_all(&dir).unwrap();
}
