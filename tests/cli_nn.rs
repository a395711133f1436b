//! End to end: `lantern nn train` writes weights and a loss curve, `lantern recon --method nn`
//! gives exactly the library's answer from those weights, the network joins `analyze mixed`, and a
//! network that does not fit the model is refused.

mod common;

use common::{assert_refused, build_model, lantern, lantern_then, scratch};
use lantern_calib::NeuralReconstructor;
use lantern_model::Reconstructor;

fn read_f64(path: &std::path::Path) -> (Vec<u64>, Vec<f64>) {
    common::read_npy(path)
}

#[test]
fn train_recon_and_study_with_the_network() {
    let dir = scratch("nn");
    let model = build_model(&dir, 32);
    let m = model.to_str().unwrap();
    let weights = dir.join("net.npz");
    let run = lantern(&[
        "nn",
        "train",
        "--model",
        m,
        "--out",
        weights.to_str().unwrap(),
        "--samples",
        "2000",
        "--test-samples",
        "300",
        "--hidden",
        "64,16",
        "--epochs",
        "4",
        "--seed",
        "3",
    ]);
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    let loss = std::fs::read_to_string(dir.join("net.loss.csv")).unwrap();
    assert_eq!(loss.lines().count(), 1 + 4, "header + one row an epoch");
    assert!(std::fs::metadata(dir.join("net.loss.png")).unwrap().len() > 1000);
    let network = NeuralReconstructor::load(&weights).unwrap();
    assert_eq!(network.hidden_sizes(), vec![64, 16]);
    // A photon count must be > 0 (`--photons`: Poisson noise on the frames).
    assert_refused(
        &lantern(&[
            "nn",
            "train",
            "--model",
            m,
            "--out",
            dir.join("bad.npz").to_str().unwrap(),
            "--samples",
            "10",
            "--photons",
            "0",
        ]),
        &["photons"],
    );

    // Intensities of a few aberrations, reconstructed by the CLI and by the library.
    let model_lib = lantern_model::model_file::load_model(&model).unwrap();
    let truth: Vec<f64> = (0..4 * 9).map(|i| 0.2 * ((i as f64) * 0.91).cos()).collect();
    let frames = model_lib.intensities_batch(&truth);
    let y = dir.join("y.npy");
    common::write_f64(&y, &[4, 19], &frames);
    let out = dir.join("c.npy");
    let recon = |extra: &[&str]| {
        let (y, out) = (y.to_str().unwrap(), out.to_str().unwrap());
        lantern_then(&["recon", "--model", m, "--intensities", y, "--out", out], extra)
    };
    let run = recon(&["--method", "nn", "--net", weights.to_str().unwrap()]);
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    let (shape, got) = read_f64(&out);
    assert_eq!(shape, vec![4, 9]);
    assert_eq!(got, network.reconstruct_batch(&frames).unwrap());
    // Warm-started from the network, the gradient solver still finds the truth.
    let run = recon(&["--method", "gradient", "--net", weights.to_str().unwrap()]);
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    let (_, got) = read_f64(&out);
    let worst = got.iter().zip(&truth).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
    assert!(worst < 1e-8, "gradient from the network: worst error {worst:e}");
    assert_refused(&recon(&["--method", "nn"]), &["--net"]);

    let study = dir.join("study");
    let run = lantern(&[
        "analyze",
        "mixed",
        "--model",
        m,
        "--samples",
        "40",
        "--net",
        weights.to_str().unwrap(),
        "--out",
        study.to_str().unwrap(),
    ]);
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    let csv = std::fs::read_to_string(study.join("mixed.csv")).unwrap();
    assert!(csv.lines().any(|l| l.starts_with("nn,")), "{csv}");

    // A network of 3 ports does not fit a 19-port model.
    let small = lantern_calib::network_training::initial_network(&[3, 4, 9], 1).unwrap();
    let small_path = dir.join("small.npz");
    small.save(&small_path).unwrap();
    assert_refused(
        &recon(&["--method", "nn", "--net", small_path.to_str().unwrap()]),
        &["small.npz", "3 ports", "19 ports"],
    );
    std::fs::remove_dir_all(&dir).unwrap();
}
