//! Optics against hcipy 0.7.1's reference values (`../shared/reference/hcipy/`).

use std::path::PathBuf;

use lantern_model::aperture::circular_aperture;
use lantern_model::array_io::{Array, read_npy};
use lantern_model::fraunhofer::{FourierMethod, Fraunhofer};
use lantern_model::psf::{intensity, strehl_from_focal};
use lantern_model::zernike::ZernikeBasis;
use lantern_model::{C64, Grid};

fn reference(name: &str) -> PathBuf {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../shared/reference/hcipy")
        .join(name);
    assert!(
        path.exists(),
        "reference file {} is missing: the shared/ folder must sit beside the repository",
        path.display()
    );
    path
}

#[test]
fn zernike_basis_equals_hcipy_to_1e12() {
    let expected: Array<f64> = read_npy(&reference("zernike_noll1to10_64px_D10m.npy"), "zernike").unwrap();
    assert_eq!(expected.shape, vec![10, 64, 64]);
    let grid = Grid::cell_centred(64, 10.0);
    let ours = ZernikeBasis::noll_range(&grid, 10.0, 1, 10).unwrap();
    let worst = ours
        .values
        .iter()
        .zip(&expected.data)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    assert!(worst < 1e-12, "largest difference {worst:e}");
}

#[test]
fn aperture_equals_hcipy() {
    let expected: Array<f64> = read_npy(&reference("aperture_64px_D10m.npy"), "aperture").unwrap();
    let ours = circular_aperture(&Grid::cell_centred(64, 10.0), 10.0);
    assert_eq!(ours, expected.data);
    assert_eq!(ours.iter().sum::<f64>(), 3228.0);
}

#[test]
fn strehl_ratios_equal_hcipy_to_1e6() {
    let text = std::fs::read_to_string(reference("zernike_strehl_ref.json")).unwrap();
    let json: serde_json::Value = serde_json::from_str(&text).unwrap();
    let pupil = Grid::cell_centred(64, 10.0);
    let aperture = circular_aperture(&pupil, 10.0);
    let basis = ZernikeBasis::noll_range(&pupil, 10.0, 1, 10).unwrap();
    // hcipy's make_focal_grid(q=4, num_airy=16) in units of lambda F: any f-number gives the
    // same Strehl; take the paper's f/6.5 at 1.55 um.
    let wavelength_m = 1.55e-6;
    let lambda_f_um = wavelength_m * 1e6 * 6.5;
    let focal = Grid::focal(4.0, 16.0, lambda_f_um);
    assert_eq!(focal.nx, 128);
    let prop = Fraunhofer::new(&pupil, &focal, wavelength_m, 6.5 * 10.0).unwrap();
    let field = |coeffs: &[f64]| -> Vec<C64> {
        (0..pupil.len())
            .map(|p| {
                let phase: f64 = coeffs.iter().enumerate().map(|(m, c)| c * basis.mode(m)[p]).sum();
                C64::from_polar(aperture[p], phase)
            })
            .collect()
    };
    let reference_image = intensity(&prop.forward(&field(&[0.0; 10])));
    let cases = json["cases"].as_object().unwrap();
    assert_eq!(cases.len(), 4);
    for (name, case) in cases {
        let coeffs: Vec<f64> = case["coeffs_noll1_to_10"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect();
        let want = case["strehl_focal_get_strehl_from_focal"].as_f64().unwrap();
        let got = strehl_from_focal(&intensity(&prop.forward(&field(&coeffs))), &reference_image);
        assert!((got - want).abs() < 1e-6, "{name}: {got} vs hcipy {want}");
    }
}

fn random_field(n: usize, seed: u64) -> Vec<C64> {
    // A deterministic pseudo-random field (no RNG needed for a dot-product test).
    (0..n)
        .map(|i| {
            let t = (i as f64 + 1.0) * (seed as f64 + 0.618);
            C64::new((t * 12.9898).sin() * 0.5, (t * 78.233).cos() * 0.5)
        })
        .collect()
}

fn dot(a: &[C64], b: &[C64], w: f64) -> C64 {
    a.iter().zip(b).map(|(x, y)| x.conj() * y).sum::<C64>() * w
}

/// On a focal window covering the whole alias period (q = 3 pixels per lambda F over P lambda F)
/// the sampled focal plane holds all the light: power is conserved exactly, by both methods.
#[test]
fn power_is_conserved_on_a_complete_focal_window() {
    let p = 32;
    let pupil = Grid::cell_centred(p, 8.0);
    let (wavelength_m, focal_length_m) = (1.55e-6, 52.0);
    let lambda_f_um = wavelength_m * focal_length_m / 8.0 * 1e6;
    let q = 3;
    let focal = Grid::cell_centred(q * p, p as f64 * lambda_f_um);
    let field = random_field(pupil.len(), 3);
    let pupil_power: f64 = field.iter().map(|z| z.norm_sqr()).sum::<f64>() * pupil.weight();
    let mft = Fraunhofer::with_method(&pupil, &focal, wavelength_m, focal_length_m, FourierMethod::Mft).unwrap();
    let fft = Fraunhofer::with_method(&pupil, &focal, wavelength_m, focal_length_m, FourierMethod::Fft(q * p)).unwrap();
    let a = mft.forward(&field);
    let b = fft.forward(&field);
    for out in [&a, &b] {
        let power: f64 = out.iter().map(|z| z.norm_sqr()).sum::<f64>() * focal.weight();
        assert!(
            (power / pupil_power - 1.0).abs() < 1e-10,
            "power ratio {}",
            power / pupil_power
        );
    }
    let worst = a.iter().zip(&b).map(|(x, y)| (x - y).norm()).fold(0.0, f64::max);
    let scale = a.iter().map(|z| z.norm()).fold(0.0, f64::max);
    assert!(worst < 1e-12 * scale, "MFT and FFT differ by {worst:e}");
    // On a complete window the adjoint is the inverse.
    let back = mft.adjoint(&a);
    let err = back.iter().zip(&field).map(|(x, y)| (x - y).norm()).fold(0.0, f64::max);
    assert!(err < 1e-12, "round trip error {err:e}");
    assert_eq!(
        Fraunhofer::new(&pupil, &focal, wavelength_m, focal_length_m)
            .unwrap()
            .method(),
        FourierMethod::Fft(96)
    );
}

/// `<F u, v>_focal = <u, F^dagger v>_pupil` for both methods on windows that do not hold all the
/// light (where the adjoint is not the inverse).
#[test]
fn adjoint_passes_the_dot_product_test() {
    let pupil = Grid::cell_centred(24, 10.0);
    let (wavelength_m, focal_length_m) = (1.55e-6, 65.0);
    let lambda_f_um = 10.075;
    let windows = [
        (Grid::cell_centred(40, 37.0), FourierMethod::Mft),
        (Grid::with_origin(30, 2.0 * lambda_f_um / 4.0 / 2.0), FourierMethod::Mft),
        (Grid::with_origin(48, lambda_f_um / 4.0), FourierMethod::Fft(96)),
    ];
    for (focal, method) in windows {
        let prop = Fraunhofer::with_method(&pupil, &focal, wavelength_m, focal_length_m, method).unwrap();
        let u = random_field(pupil.len(), 1);
        let v = random_field(focal.len(), 2);
        let lhs = dot(&prop.forward(&u), &v, focal.weight());
        let rhs = dot(&u, &prop.adjoint(&v), pupil.weight());
        assert!(
            (lhs - rhs).norm() < 1e-12 * lhs.norm().max(1e-30),
            "{method:?}: {lhs} vs {rhs}"
        );
    }
}

/// The Airy pattern's peak: a uniform circular pupil of unit power gives
/// `I(0) = (pi D^2 / 4) / (lambda f)^2` on the axis (Goodman eq. 4-31), in the discrete form.
#[test]
fn on_axis_intensity_matches_the_pupil_area() {
    let pupil = Grid::cell_centred(64, 10.0);
    let amplitude = circular_aperture(&pupil, 10.0);
    let area: f64 = amplitude.iter().sum::<f64>() * pupil.weight();
    let field: Vec<C64> = amplitude.iter().map(|&a| C64::new(a / area.sqrt(), 0.0)).collect();
    let focal = Grid::with_origin(5, 1.0);
    let (wavelength_m, focal_length_m) = (1.55e-6, 65.0);
    let centre = Fraunhofer::new(&pupil, &focal, wavelength_m, focal_length_m)
        .unwrap()
        .forward(&field)[12];
    let lambda_f_um2 = wavelength_m * focal_length_m * 1e12;
    let want = area * 1e12 / (lambda_f_um2 * lambda_f_um2);
    assert!((centre.norm_sqr() / want - 1.0).abs() < 1e-12);
}
