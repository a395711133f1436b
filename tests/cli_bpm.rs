//! End to end through the binary: `lantern bpm` on a small lantern (coarse grid), its cache,
//! one port alone, a model built from the basis, and bad geometries refused in one line.

mod common;

use common::{assert_refused, lantern, scratch};

const SMALL: &str = r#"
wavelength_um = 1.55
jacket_index = 1.4450035155666576
cladding_index = 1.4504
core_index = 1.46076
cladding_radius_um = 10.0
length_um = 3000.0
taper_factor = 4.0
[[cores]]
x_um = 0.0
y_um = 0.0
radius_um = 0.55
[[cores]]
x_um = 5.0
y_um = 0.0
radius_um = 0.55
[[cores]]
x_um = -2.5
y_um = 4.33
radius_um = 0.55
"#;

fn read_c128(path: &std::path::Path, name: &str) -> (Vec<u64>, Vec<num_complex::Complex64>) {
    let mut npz = npyz::npz::NpzArchive::open(path).unwrap();
    let a = npz.by_name(name).unwrap().unwrap();
    assert_eq!(a.dtype().descr(), "'<c16'");
    let shape = a.shape().to_vec();
    (shape, a.into_vec().unwrap())
}

/// `lantern bpm` on a coarse grid (96 um wide would not hold the large end; 128 um does).
fn bpm(geometry: &str, out: &std::path::Path, extra: &[&str]) -> std::process::Output {
    let mut args = vec![
        "bpm",
        "--geometry",
        geometry,
        "--width-um",
        "128",
        "--dz-um",
        "100",
        "--window-um",
        "48",
    ];
    args.extend_from_slice(extra);
    args.extend(["--out", out.to_str().unwrap()]);
    lantern(&args)
}

#[test]
fn basis_cache_port_and_model() {
    let dir = scratch("bpm-run");
    let geometry = dir.join("small.toml");
    std::fs::write(&geometry, SMALL).unwrap();
    let g = geometry.to_str().unwrap();
    let cache = dir.join("cache");
    let cache_args = ["--cache-dir", cache.to_str().unwrap()];
    let basis = dir.join("basis.npz");
    let out = bpm(g, &basis, &cache_args);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let (shape, fields) = read_c128(&basis, "fields");
    // The 48 um window on the entrance grid, whose pitch is finer than the 1 um of the single-mode
    // end by as much as the grid still holds the window at the entrance (128 / (1.2 x 48)).
    let pitch_um = 1.0 / (128.0f64 / (1.2 * 48.0));
    let n = shape[1];
    assert_eq!(shape, [3, n, n]);
    assert!(
        (n as f64 * pitch_um - 48.0).abs() <= pitch_um,
        "{n} pixels of {pitch_um} um"
    );
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("basis.json")).unwrap()).unwrap();
    // Each port's power at the entrance, per solve (the default extrapolates from two): never
    // above the launch, and what is lost went into the absorbing layers.
    let powers: Vec<f64> = summary["power_at_entrance"]
        .as_array()
        .unwrap()
        .iter()
        .flat_map(|v| v.as_array().unwrap().iter().map(|p| p.as_f64().unwrap()))
        .collect();
    assert_eq!(powers.len(), 6, "{powers:?}");
    assert!(powers.iter().all(|p| (0.8..=1.0).contains(p)), "{powers:?}");
    for f in ["basis_intensities.png", "basis_power_along_z.png"] {
        assert!(std::fs::metadata(dir.join(f)).unwrap().len() > 1000, "{f}");
    }
    // The cache serves the same numbers (two solves a port).
    assert_eq!(std::fs::read_dir(&cache).unwrap().count(), 6);
    let again = dir.join("again.npz");
    assert!(bpm(g, &again, &cache_args).status.success());
    assert_eq!(read_c128(&again, "fields").1, fields);
    // One port alone, computed afresh, equals that port of the basis.
    let one = dir.join("one.npz");
    let out = bpm(g, &one, &["--no-cache", "--port", "2"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let (shape, port) = read_c128(&one, "fields");
    assert_eq!(shape, [1, n, n]);
    assert_eq!(port, fields[2 * (n * n) as usize..].to_vec());
    // A lantern model from the basis, as from the ideal one.
    let model = dir.join("model.npz");
    let out = lantern(&[
        "model",
        "build",
        "--basis",
        basis.to_str().unwrap(),
        "--pupil-pixels",
        "24",
        "--out",
        model.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let info = String::from_utf8_lossy(&lantern(&["model", "info", model.to_str().unwrap()]).stdout).to_string();
    assert!(info.contains("N = 3 ports") && info.contains("basis.npz"), "{info}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn bad_geometries_are_refused_in_one_line() {
    let dir = scratch("bpm-bad");
    let cases = [
        (SMALL.replace("x_um = 5.0", "x_um = 0.5"), "overlap"),
        (SMALL.replace("x_um = 5.0", "x_um = 9.9"), "outside the cladding"),
        (
            SMALL.replace("core_index = 1.46076", "core_index = 1.44"),
            "guide nothing",
        ),
        (SMALL.replace("radius_um = 0.55", "radius_um = 0.05"), "guides no mode"),
        (
            SMALL.replace("taper_factor = 4.0", "taper_factor = 40.0"),
            "widen the grid",
        ),
        (SMALL.replace("length_um", "lenght_um"), "lenght_um"),
    ];
    let out_path = dir.join("x.npz");
    for (i, (text, needle)) in cases.iter().enumerate() {
        let path = dir.join(format!("g{i}.toml"));
        std::fs::write(&path, text).unwrap();
        assert_refused(
            &bpm(path.to_str().unwrap(), &out_path, &["--no-cache"]),
            &[needle, &format!("g{i}.toml")],
        );
    }
    assert!(!out_path.exists());
    std::fs::remove_dir_all(&dir).unwrap();
}
