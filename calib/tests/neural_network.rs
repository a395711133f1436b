//! The neural-network reconstructor: its forward pass against a plain double-precision
//! evaluation, its `.npz` round trip and refusals, and training on the paper's ideal lantern that
//! must beat the linear reconstructor on held-out frames and be reproducible from its seed.

use lantern_calib::neural_network::DenseLayer;
use lantern_calib::{
    FrameSet, LinearReconstructor, NeuralReconstructor, Regularisation, TrainingSettings, train_network,
};
use lantern_model::array_io::NpzOut;
use lantern_model::ideal_lantern::IdealLanternSpec;
use lantern_model::{Injection, LanternModel, LanternOptics, Reconstructor};

fn paper_model() -> LanternModel {
    let lantern = IdealLanternSpec::default().build(1.55, 1).unwrap();
    let nolls: Vec<usize> = (2..=10).collect();
    LanternOptics::new(Injection::default(), &nolls, lantern.basis, lantern.propagation)
        .unwrap()
        .collapse()
        .unwrap()
}

fn scratch(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("lantern-nn-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// A 3 -> 4 -> 2 network with fixed, irregular weights.
fn small_network() -> NeuralReconstructor {
    let layer = |inputs: usize, outputs: usize, phase: f32| DenseLayer {
        weight: (0..inputs * outputs).map(|i| (i as f32 * 0.37 + phase).sin()).collect(),
        bias: (0..outputs).map(|i| 0.1 * (i as f32 - phase)).collect(),
    };
    NeuralReconstructor::new(
        vec![0.2, 0.1, 0.3],
        vec![0.5, 2.0, 1.0],
        vec![layer(3, 4, 0.3), layer(4, 2, 1.1)],
    )
    .unwrap()
}

/// The same network evaluated in f64 with explicit loops: standardise, x W + b, ReLU between.
fn reference_forward(net: &NeuralReconstructor, mean: &[f64], scale: &[f64], intensities: &[f64]) -> Vec<f64> {
    let mut x: Vec<f64> = intensities
        .iter()
        .zip(mean)
        .zip(scale)
        .map(|((v, m), s)| (v - m) / s)
        .collect();
    let last = net.layers().len() - 1;
    for (k, layer) in net.layers().iter().enumerate() {
        let outputs = layer.outputs();
        let mut y: Vec<f64> = layer.bias.iter().map(|&b| b as f64).collect();
        for (xi, row) in x.iter().zip(layer.weight.chunks_exact(outputs)) {
            for (yo, w) in y.iter_mut().zip(row) {
                *yo += xi * *w as f64;
            }
        }
        if k < last {
            y.iter_mut().for_each(|v| *v = v.max(0.0));
        }
        x = y;
    }
    x
}

#[test]
fn forward_pass_matches_a_double_precision_evaluation() {
    let net = small_network();
    let (mean, scale) = ([0.2, 0.1, 0.3], [0.5, 2.0, 1.0]);
    let frames = [[0.9, -0.4, 0.05], [0.0, 0.0, 0.0], [0.3, 1.7, -0.2]];
    let batch: Vec<f64> = frames.iter().flatten().copied().collect();
    let together = net.reconstruct_batch(&batch).unwrap();
    for (s, frame) in frames.iter().enumerate() {
        let want = reference_forward(&net, &mean, &scale, frame);
        let one = net.reconstruct(frame).unwrap();
        for k in 0..2 {
            assert!(
                (one[k] - want[k]).abs() < 1e-5,
                "frame {s} output {k}: {} vs {}",
                one[k],
                want[k]
            );
            assert!((together[s * 2 + k] - want[k]).abs() < 1e-5);
        }
    }
    assert_eq!((net.n_ports(), net.n_modes(), net.hidden_sizes()), (3, 2, vec![4]));
}

#[test]
fn weights_round_trip_and_bad_files_are_refused() {
    let dir = scratch("io");
    let net = small_network();
    let path = dir.join("net.npz");
    net.save(&path).unwrap();
    assert_eq!(NeuralReconstructor::load(&path).unwrap(), net);

    // A second layer whose weight does not chain onto the first.
    let bad = dir.join("bad_chain.npz");
    let mut out = NpzOut::create(&bad).unwrap();
    out.add("input_mean", &[3], &[0.0f32; 3]).unwrap();
    out.add("input_scale", &[3], &[1.0f32; 3]).unwrap();
    out.add("weight_0", &[3, 4], &[0.5f32; 12]).unwrap();
    out.add("bias_0", &[4], &[0.0f32; 4]).unwrap();
    out.add("weight_1", &[5, 2], &[0.5f32; 10]).unwrap();
    out.add("bias_1", &[2], &[0.0f32; 2]).unwrap();
    out.finish().unwrap();
    let message = NeuralReconstructor::load(&bad).unwrap_err().to_string();
    assert!(
        message.contains("bad_chain.npz") && message.contains("weight_1"),
        "{message}"
    );

    // A NaN weight, a missing bias, a zero scale.
    let write = |name: &str, weight: &[f32], bias: bool, scale: f32| {
        let path = dir.join(name);
        let mut out = NpzOut::create(&path).unwrap();
        out.add("input_mean", &[3], &[0.0f32; 3]).unwrap();
        out.add("input_scale", &[3], &[scale; 3]).unwrap();
        out.add("weight_0", &[3, 2], weight).unwrap();
        if bias {
            out.add("bias_0", &[2], &[0.0f32; 2]).unwrap();
        }
        out.finish().unwrap();
        NeuralReconstructor::load(&path).unwrap_err().to_string()
    };
    let mut weight = [0.25f32; 6];
    weight[4] = f32::NAN;
    assert!(write("nan.npz", &weight, true, 1.0).contains("non-finite"));
    assert!(write("nobias.npz", &[0.25; 6], false, 1.0).contains("bias_0"));
    assert!(write("zero_scale.npz", &[0.25; 6], true, 0.0).contains("input_scale"));

    // Frames of the wrong size or with NaN are refused by the reconstructor.
    assert!(net.reconstruct(&[0.1, 0.2]).is_err());
    assert!(net.reconstruct(&[0.1, f64::NAN, 0.2]).is_err());
    assert!(net.reconstruct(&[0.1, -1e-4, 0.2]).is_ok());
    std::fs::remove_dir_all(dir).ok();
}

/// A small network trained on 4,000 frames of the ideal lantern (RMS up to 0.6 rad) must recover
/// held-out frames better than the linear reconstructor and far better than guessing zero
/// (`sqrt(0.6^2 / 3)` = 0.35 rad), and the same seed must give the same network.
#[test]
fn training_beats_linear_on_held_out_frames_and_is_seeded() {
    let model = paper_model();
    let train = FrameSet::simulate(&model, 4000, 0.6, 11).unwrap();
    let test = FrameSet::simulate(&model, 1000, 0.6, 12).unwrap();
    let settings = TrainingSettings {
        hidden: vec![128, 32],
        epochs: 25,
        batch_size: 64,
        learning_rate: 2e-3,
        final_learning_rate: 1e-4,
        weight_decay: 0.0,
        seed: 5,
    };
    let mut epochs = 0;
    let (net, history) = train_network(&train, &test, &settings, |_| epochs += 1).unwrap();
    assert_eq!((epochs, history.len()), (25, 25));
    let nn = test.residual_rms_rad(&net).unwrap();
    assert!((history[24].test_rms_rad - nn).abs() < 1e-12);
    let linear = LinearReconstructor::calibrate(&model, 0.01, Regularisation::Cutoff { fraction: 1e-3 }).unwrap();
    let linear_rms = test.residual_rms_rad(&linear).unwrap();
    assert!(nn < 0.5 * linear_rms, "network {nn} rad vs linear {linear_rms} rad");
    assert!(history[24].train_rms_rad < 0.5 * history[0].train_rms_rad);

    let short = TrainingSettings {
        epochs: 2,
        ..settings.clone()
    };
    let (a, _) = train_network(&train, &test, &short, |_| {}).unwrap();
    let (b, _) = train_network(&train, &test, &short, |_| {}).unwrap();
    let (c, _) = train_network(&train, &test, &TrainingSettings { seed: 6, ..short }, |_| {}).unwrap();
    assert_eq!(a, b);
    assert_ne!(a, c);

    let bad = TrainingSettings { epochs: 0, ..settings };
    assert!(train_network(&train, &test, &bad, |_| {}).is_err());
}

/// The photons a network was trained at travel with its weights (absent: noise free), and a
/// count that is not a photon number is refused.
#[test]
fn a_network_keeps_the_photons_it_was_trained_at() {
    let dir = scratch("photons");
    let path = dir.join("noisy.npz");
    small_network()
        .with_training_photons(50.0)
        .unwrap()
        .save(&path)
        .unwrap();
    assert_eq!(NeuralReconstructor::load(&path).unwrap().training_photons(), Some(50.0));
    let plain = dir.join("plain.npz");
    small_network().save(&plain).unwrap();
    assert_eq!(NeuralReconstructor::load(&plain).unwrap().training_photons(), None);
    for bad in [0.0, -1.0, f64::NAN, f64::INFINITY] {
        assert!(small_network().with_training_photons(bad).is_err(), "{bad}");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

/// A flux-matched network scales each frame to its flux before reading it, keeps that flux in its
/// file, and its training frames are scaled so; frames read two ways cannot train one network.
#[test]
fn a_flux_matched_network_reads_the_ports_shape() {
    use lantern_model::PortFlux;
    let dir = scratch("flux");
    let net = small_network().with_matched_flux(1.3).unwrap();
    let frame = [0.9, 0.2, 0.05];
    let lowered: Vec<f64> = frame.iter().map(|v| 0.6 * v).collect();
    let (a, b) = (net.reconstruct(&frame).unwrap(), net.reconstruct(&lowered).unwrap());
    for (x, y) in a.iter().zip(&b) {
        assert!((x - y).abs() < 1e-6 * x.abs().max(1.0), "{a:?} {b:?}");
    }
    // Without the flux, the same weights read the drop.
    let plain = small_network();
    assert!((plain.reconstruct(&frame).unwrap()[0] - plain.reconstruct(&lowered).unwrap()[0]).abs() > 1e-3);
    let path = dir.join("matched.npz");
    net.save(&path).unwrap();
    let back = NeuralReconstructor::load(&path).unwrap();
    assert_eq!(back.matched_flux(), Some(1.3));
    assert!(small_network().with_matched_flux(0.0).is_err());

    let model = paper_model();
    let flat: f64 = model.intensities(&[0.0; 9]).iter().sum();
    let frames = FrameSet::simulate_reading(&model, 20, 1.0, 3, PortFlux::Matched, None).unwrap();
    assert_eq!(frames.matched_flux, Some(flat));
    for f in frames.intensities.chunks_exact(19) {
        assert!((f.iter().sum::<f64>() - flat).abs() < 1e-12);
    }
    let absolute = FrameSet::simulate(&model, 20, 1.0, 4).unwrap();
    let settings = TrainingSettings {
        epochs: 1,
        ..TrainingSettings::default()
    };
    assert!(train_network(&frames, &absolute, &settings, |_| ()).is_err());
}

/// Frames with photon noise are the noise-free frames drawn as Poisson counts of `photons x I_n`
/// over `photons`: whole counts, the noise-free frame's mean, its variance `I_n / photons`
/// (within 5 standard errors over 2,000 frames), the same draw for the same seed; and a photon
/// count <= 0 is refused.
#[test]
fn noisy_frames_are_poisson_counts_of_the_noise_free_ones() {
    use lantern_model::PortFlux;
    let model = paper_model();
    let photons = 50.0;
    let frames = 2000;
    let clean = FrameSet::simulate_reading(&model, frames, 1.0, 5, PortFlux::Absolute, None).unwrap();
    let noisy = FrameSet::simulate_reading(&model, frames, 1.0, 5, PortFlux::Absolute, Some(photons)).unwrap();
    assert_eq!(clean.coefficients, noisy.coefficients, "the same draw of aberrations");
    let counts: Vec<f64> = noisy.intensities.iter().map(|v| v * photons).collect();
    assert!(counts.iter().all(|c| (c - c.round()).abs() < 1e-9 && *c >= 0.0));
    // Standardised residuals (y - I) / sqrt(I / photons): mean 0 and variance 1 for Poisson
    // counts (ports of a mean count of 1 or more, where the sample variance is steady).
    let z: Vec<f64> = clean
        .intensities
        .iter()
        .zip(&noisy.intensities)
        .filter(|(i, _)| **i * photons >= 1.0)
        .map(|(i, y)| (y - i) / (i / photons).sqrt())
        .collect();
    let n = z.len() as f64;
    let mean = z.iter().sum::<f64>() / n;
    let variance = z.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0);
    assert!(mean.abs() < 5.0 / n.sqrt(), "mean {mean}");
    assert!((variance - 1.0).abs() < 5.0 * (3.0 / n).sqrt(), "variance {variance}");
    let again = FrameSet::simulate_reading(&model, frames, 1.0, 5, PortFlux::Absolute, Some(photons)).unwrap();
    assert_eq!(again.intensities, noisy.intensities);
    assert!(FrameSet::simulate_reading(&model, 10, 1.0, 5, PortFlux::Absolute, Some(0.0)).is_err());
}
