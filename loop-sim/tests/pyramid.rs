//! The modulated pyramid against hcipy 0.7.1 (`tests/data/pyramid_hcipy.py`), conservation of
//! light, and the linearity its reconstructor relies on.

use lantern_loop::modal_dm::ModalDm;
use lantern_loop::pupil::{Pupil, TelescopeSpec};
use lantern_loop::pyramid::{ModulatedPyramid, PyramidSpec};
use lantern_loop::pyramid_calibration::{PyramidCalibrationSpec, PyramidReconstructor};
use num_complex::Complex64 as C64;

fn pupil(pixels: usize) -> Pupil {
    Pupil::new(TelescopeSpec {
        pupil_pixels: pixels,
        // hcipy's reference pupil: a hard-edged aperture at the pixel centres.
        aperture_supersampling: 1,
        ..TelescopeSpec::default()
    })
    .unwrap()
}

fn tilted(pupil: &Pupil, delta_lambda_over_d: f64) -> Vec<C64> {
    let n = pupil.pixels();
    let d = pupil.spec.diameter_m;
    let phase: Vec<f64> = (0..n * n)
        .map(|i| 2.0 * std::f64::consts::PI * delta_lambda_over_d * pupil.grid.x(i % n) / d)
        .collect();
    let mut field = vec![C64::default(); n * n];
    pupil.field_into(&phase, &mut field);
    field
}

/// `(flux of the +x images - flux of the -x images) / total` of a detector image.
fn x_signal(image: &[f64]) -> f64 {
    let q = image.len() / 4;
    let flux: Vec<f64> = image.chunks_exact(q).map(|c| c.iter().sum()).collect();
    (flux[1] + flux[3] - flux[0] - flux[2]) / flux.iter().sum::<f64>()
}

#[test]
fn tilt_response_matches_hcipy() {
    let text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/pyramid_hcipy.json")).unwrap();
    let reference: serde_json::Value = serde_json::from_str(&text).unwrap();
    let deltas: Vec<f64> = serde_json::from_value(reference["tilt_lambda_over_d"].clone()).unwrap();
    let sx: Vec<f64> = serde_json::from_value(reference["sx"].clone()).unwrap();
    // hcipy's relay point-reflects the images (a +x tilt lights the images at x < 0); ours
    // does not, so its signal is the negative of hcipy's. hcipy's fluxes are over its whole
    // output plane; at q = 2 our four windows tile ours, so both count the same light (with
    // q = 3 the light between the windows is not read and sx rises by up to 0.03 at the edges
    // of the staircase, delta = 3 and 5). The steps of the 12-point staircase depend on how the
    // focal plane is sampled against the modulation points (hcipy samples the apex, we sample
    // half a pixel off it): agreement to 0.02 (0.005 away from the steps).
    let pupil = pupil(120);
    let spec = PyramidSpec {
        focal_sampling: 2,
        detector_binning: 1,
        ..PyramidSpec::default()
    };
    let pyramid = ModulatedPyramid::new(&pupil, spec).unwrap();
    for (&delta, &want) in deltas.iter().zip(&sx) {
        let got = x_signal(&pyramid.detector_image(&tilted(&pupil, delta)));
        assert!(
            (got + want).abs() < 0.02,
            "tilt {delta} lambda/D: sx {got} vs hcipy {}",
            -want
        );
    }
}

#[test]
fn four_adjacent_images_hold_all_the_light_and_share_it_equally_when_flat() {
    let pupil = pupil(40);
    let spec = PyramidSpec {
        focal_sampling: 2,
        detector_binning: 2,
        ..PyramidSpec::default()
    };
    let pyramid = ModulatedPyramid::new(&pupil, spec).unwrap();
    let power: f64 = pupil.amplitude.iter().map(|a| a * a).sum();
    let flat: Vec<C64> = pupil.amplitude.iter().map(|&a| C64::new(a, 0.0)).collect();
    for field in [flat, tilted(&pupil, 2.7)] {
        let image = pyramid.detector_image(&field);
        let total: f64 = image.iter().sum();
        assert!((total / power - 1.0).abs() < 1e-5, "{total} vs {power}");
    }
    let image = pyramid.detector_image(&pupil.amplitude.iter().map(|&a| C64::new(a, 0.0)).collect::<Vec<_>>());
    let q = image.len() / 4;
    for quadrant in image.chunks_exact(q) {
        let f = quadrant.iter().sum::<f64>() / power;
        assert!((f - 0.25).abs() < 1e-5, "{f}");
    }
}

#[test]
fn reconstructor_recovers_small_mode_mixtures() {
    let pupil = pupil(48);
    let dm = ModalDm::new(&pupil, 30).unwrap();
    let pyramid = ModulatedPyramid::new(&pupil, PyramidSpec::default()).unwrap();
    let reconstructor =
        PyramidReconstructor::calibrate(&pupil, &dm, &pyramid, PyramidCalibrationSpec::default(), &|| ()).unwrap();
    let truth: Vec<f64> = (0..30).map(|k| 0.02 * ((k * 7 % 11) as f64 / 5.0 - 1.0)).collect();
    let mut phase = vec![0.0; pupil.amplitude.len()];
    dm.phase_into(&truth, &mut phase);
    let mut field = vec![C64::default(); phase.len()];
    pupil.field_into(&phase, &mut field);
    let estimate = reconstructor.reconstruct(&pyramid.signal(&field));
    let error: f64 = truth
        .iter()
        .zip(&estimate)
        .map(|(t, e)| (t - e).powi(2))
        .sum::<f64>()
        .sqrt();
    let norm: f64 = truth.iter().map(|t| t * t).sum::<f64>().sqrt();
    // Second-order terms of a 0.1 rad RMS mixture: a few per cent.
    assert!(error < 0.05 * norm, "error {error} of {norm}");
    // And the response is linear: half the mixture, half the estimate (to second order).
    let half: Vec<f64> = phase.iter().map(|p| 0.5 * p).collect();
    pupil.field_into(&half, &mut field);
    let estimate_half = reconstructor.reconstruct(&pyramid.signal(&field));
    for (e, h) in estimate.iter().zip(&estimate_half) {
        assert!((e - 2.0 * h).abs() < 0.05 * norm, "{e} vs 2 x {h}");
    }
}

#[test]
fn refuses_bad_parameters() {
    let pupil = pupil(40);
    for spec in [
        PyramidSpec {
            modulation_steps: 0,
            ..PyramidSpec::default()
        },
        PyramidSpec {
            detector_binning: 3,
            ..PyramidSpec::default()
        },
        PyramidSpec {
            focal_sampling: 1,
            ..PyramidSpec::default()
        },
        PyramidSpec {
            modulation_radius_lambda_over_d: f64::NAN,
            ..PyramidSpec::default()
        },
    ] {
        let message = ModulatedPyramid::new(&pupil, spec).unwrap_err().to_string();
        assert!(message.contains("pyramid"), "{message}");
    }
}

/// Photon counts on the detector: the signal's error against the noise-free one has the Poisson
/// variance of each pixel's count over the photons (`sum_i p_i (1 - p_i) / P` in all, `p_i` the
/// pixel's share of the light; the frame's detected light is the flat frame's at q = 2), so it
/// falls as `1 / sqrt(P)`; the valid pixels' summed signal has the binomial variance that
/// normalising by the counted total leaves (`q (1 - q) / P`, against `q / P` for a fixed total);
/// the same seed draws the same frame.
#[test]
fn photon_counts_scatter_the_signal_by_their_poisson_variance() {
    use rand::SeedableRng;
    use rand::rngs::StdRng;
    let pupil = pupil(48);
    let pyramid = ModulatedPyramid::new(&pupil, PyramidSpec::default()).unwrap();
    let field = tilted(&pupil, 0.7);
    let clean = pyramid.signal(&field);
    let image = pyramid.detector_image(&field);
    let flat: Vec<C64> = pupil.amplitude.iter().map(|&a| C64::new(a, 0.0)).collect();
    let light: f64 = pyramid.detector_image(&flat).iter().sum();
    // The share of the light of each detector pixel the signal reads.
    let valid_shares: Vec<f64> = pyramid.valid_pixels().iter().map(|&i| image[i] / light).collect();
    assert_eq!(valid_shares.len(), pyramid.n_signals());
    let mut rms_at = Vec::new();
    for photons in [1e4, 1e6] {
        let (mut squared, draws) = (0.0, 20);
        let mut rng = StdRng::seed_from_u64(3);
        for _ in 0..draws {
            let noisy = pyramid.signal_with_photons(&field, photons, &mut rng);
            squared += noisy.iter().zip(&clean).map(|(a, b)| (a - b).powi(2)).sum::<f64>();
        }
        let measured = squared / draws as f64;
        // The counted total normalises the frame, so a pixel's error is its count's minus its
        // share of the total's: variance p (1 - p) / P. Only the valid pixels are read.
        let expected: f64 = valid_shares.iter().map(|p| p * (1.0 - p)).sum::<f64>() / photons;
        let ratio = measured / expected;
        assert!(
            (0.9..1.1).contains(&ratio),
            "{photons} photons: {measured:.3e} vs {expected:.3e}"
        );
        rms_at.push(measured.sqrt());
    }
    let fall = rms_at[0] / rms_at[1];
    assert!((9.0..11.0).contains(&fall), "the error falls as 1/sqrt(P): {fall}");
    // Normalised by the counted total, the valid pixels' summed signal is a binomial share of
    // the counts: variance q (1 - q) / P with q the valid pixels' share of the light (q / P if
    // a fixed total normalised it).
    let q: f64 = valid_shares.iter().sum();
    let clean_sum: f64 = clean.iter().sum();
    let (photons, draws) = (1e4, 1600);
    let mut rng = StdRng::seed_from_u64(11);
    let variance = (0..draws)
        .map(|_| {
            let noisy: f64 = pyramid.signal_with_photons(&field, photons, &mut rng).iter().sum();
            (noisy - clean_sum).powi(2)
        })
        .sum::<f64>()
        / draws as f64;
    let ratio = variance / (q * (1.0 - q) / photons);
    assert!(
        (0.85..1.15).contains(&ratio) && q / (q * (1.0 - q)) > 2.0,
        "valid share {q}: summed-signal variance {variance:.3e}, {ratio} of the binomial's"
    );
    let once = |seed| pyramid.signal_with_photons(&field, 1e3, &mut StdRng::seed_from_u64(seed));
    assert_eq!(once(5), once(5));
    assert_ne!(once(5), once(6));
}
