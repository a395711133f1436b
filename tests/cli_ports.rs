//! End to end: `lantern ports extract` measures known spot fluxes in a FITS cube and in a `.npy`
//! stack, and refuses malformed files with one line.

mod common;

use std::path::Path;

use common::{assert_refused, lantern, scratch, write_f64};
use npyz::NpyFile;

const H: usize = 32;
const W: usize = 40;
/// Spots `(x, y, flux)`, in raster order.
const SPOTS: [(f64, f64, f64); 3] = [(8.2, 7.6, 400.0), (29.5, 8.1, 250.0), (18.4, 23.0, 300.0)];

/// Two frames of Gaussian spots (sigma 1 px) on a background of 10, the second twice as bright.
fn frames() -> Vec<f64> {
    (0..2 * H * W)
        .map(|i| {
            let (q, x, y) = (i / (H * W), (i % W) as f64, (i / W % H) as f64);
            10.0 + SPOTS
                .iter()
                .map(|(cx, cy, f)| {
                    (q + 1) as f64 * f / (2.0 * std::f64::consts::PI)
                        * (-((x - cx).powi(2) + (y - cy).powi(2)) / 2.0).exp()
                })
                .sum::<f64>()
        })
        .collect()
}

/// A FITS primary HDU of the given BITPIX header (data written as float64) holding `data`
/// `[frames, H, W]`, a 2-D image (NAXIS = 2) for `frames = None`.
fn write_fits(path: &Path, data: &[f64], bitpix: &str, frames: Option<usize>) {
    let mut cards = vec![
        "SIMPLE  =                    T".to_string(),
        format!("BITPIX  = {bitpix:>20}"),
        format!("NAXIS   = {:>20}", if frames.is_some() { 3 } else { 2 }),
        format!("NAXIS1  = {W:>20}"),
        format!("NAXIS2  = {H:>20}"),
    ];
    cards.extend(frames.map(|q| format!("NAXIS3  = {q:>20}")));
    cards.push("END".into());
    let mut bytes: Vec<u8> = cards.iter().flat_map(|c| format!("{c:<80}").into_bytes()).collect();
    bytes.resize(2880, b' ');
    bytes.extend(data.iter().flat_map(|v| v.to_be_bytes()));
    bytes.resize(bytes.len().div_ceil(2880) * 2880, 0);
    std::fs::write(path, bytes).unwrap();
}

fn extract(frames: &Path, out: &Path) -> std::process::Output {
    lantern(&[
        "ports",
        "extract",
        "--frames",
        frames.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--ports",
        "3",
    ])
}

#[test]
fn fits_and_npy_frames_give_the_spot_fluxes() {
    let dir = scratch("ports");
    let data = frames();
    let fits = dir.join("frames.fits");
    write_fits(&fits, &data, "-64", Some(2));
    let npy = dir.join("frames.npy");
    write_f64(&npy, &[2, H as u64, W as u64], &data);
    for frames in [&fits, &npy] {
        let out = dir.join("y.npy");
        let run = extract(frames, &out);
        assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
        let y: Vec<f64> = NpyFile::new(std::fs::File::open(&out).unwrap())
            .unwrap()
            .into_vec()
            .unwrap();
        for q in 0..2 {
            for (k, (_, _, f)) in SPOTS.iter().enumerate() {
                let want = (q + 1) as f64 * f;
                assert!((y[q * 3 + k] - want).abs() < 0.02 * want, "{} vs {want}", y[q * 3 + k]);
            }
        }
        assert!(dir.join("y_ports.json").exists());
    }
}

/// A single 2-D image (FITS NAXIS = 2) is one frame.
#[test]
fn a_single_fits_image_is_one_frame() {
    let dir = scratch("ports-image");
    let fits = dir.join("image.fits");
    write_fits(&fits, &frames()[..H * W], "-64", None);
    let out = dir.join("y.npy");
    let run = extract(&fits, &out);
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    assert!(String::from_utf8_lossy(&run.stdout).contains("3 ports in 1 frames"));
    let y: Vec<f64> = NpyFile::new(std::fs::File::open(&out).unwrap())
        .unwrap()
        .into_vec()
        .unwrap();
    for (k, (_, _, f)) in SPOTS.iter().enumerate() {
        assert!((y[k] - f).abs() < 0.02 * f, "{} vs {f}", y[k]);
    }
}

#[test]
fn given_positions_are_measured_in_their_order() {
    let dir = scratch("ports-given");
    let npy = dir.join("frames.npy");
    write_f64(&npy, &[2, H as u64, W as u64], &frames());
    let positions = dir.join("p.json");
    let reversed: Vec<serde_json::Value> = SPOTS
        .iter()
        .rev()
        .map(|(x, y, _)| serde_json::json!({"x": x, "y": y}))
        .collect();
    std::fs::write(&positions, serde_json::to_string(&reversed).unwrap()).unwrap();
    let out = dir.join("y.npy");
    let run = lantern(&[
        "ports",
        "extract",
        "--frames",
        npy.to_str().unwrap(),
        "--positions",
        positions.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    let y: Vec<f64> = NpyFile::new(std::fs::File::open(&out).unwrap())
        .unwrap()
        .into_vec()
        .unwrap();
    for (k, (_, _, f)) in SPOTS.iter().rev().enumerate() {
        assert!((y[k] - f).abs() < 0.02 * f, "{} vs {f}", y[k]);
    }
    std::fs::write(&positions, "[{\"x\": 100.0, \"y\": 3.0}]").unwrap();
    let outside = lantern(&[
        "ports",
        "extract",
        "--frames",
        npy.to_str().unwrap(),
        "--positions",
        positions.to_str().unwrap(),
        "--out",
        dir.join("z.npy").to_str().unwrap(),
    ]);
    assert_refused(&outside, &["frames.npy", "port 0", "outside"]);
    assert!(!dir.join("z.npy").exists());
}

#[test]
fn malformed_frames_are_refused() {
    let dir = scratch("ports-refuse");
    let out = dir.join("y.npy");
    let fits = dir.join("bad.fits");
    write_fits(&fits, &frames(), "64", Some(2));
    assert_refused(&extract(&fits, &out), &["bad.fits", "BITPIX = 64"]);
    std::fs::write(&fits, b"SIMPLE  = T").unwrap();
    assert_refused(&extract(&fits, &out), &["bad.fits", "END"]);
    let npy = dir.join("flat.npy");
    write_f64(&npy, &[H as u64 * W as u64], &vec![1.0; H * W]);
    assert_refused(&extract(&npy, &out), &["flat.npy", "[Q, H, W]"]);
    write_f64(&npy, &[H as u64, W as u64], &vec![1.0; H * W]);
    assert_refused(&extract(&npy, &out), &["flat.npy", "found 0 ports", "expected 3"]);
    assert!(!out.exists());
}
