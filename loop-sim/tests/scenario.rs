//! Scenario files: the shipped example is the paper's system, and bad files are refused in one
//! line that names the file, the line and the field.

use std::path::Path;

use lantern_loop::Scenario;

#[test]
fn the_example_is_the_papers_system() {
    let path = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../examples/paper-scao.toml"));
    let scenario = Scenario::load(path).unwrap();
    assert_eq!(scenario, Scenario::default());
    assert_eq!(scenario.turbulence.d_over_r0, [8.0, 16.0, 32.0, 64.0]);
    assert_eq!(
        (scenario.control.gain, scenario.control.leak, scenario.control.cutoff_hz),
        (0.3, 0.999, 30.0)
    );
    assert_eq!(
        (scenario.ncpa.nolls.as_slice(), scenario.ncpa.rad.as_slice()),
        (&[4][..], &[0.3][..])
    );
}

#[test]
fn bad_files_are_refused_in_one_line() {
    let dir = std::env::temp_dir().join(format!("lantern-scenario-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    for (text, expected) in [
        ("[control]\nbogus = 1\n", "line 2: unknown field `bogus`"),
        ("[control]\ngain = 1.5\n", "gain = 1.5"),
        ("[turbulence]\nd_over_r0 = [8.0, -1.0]\n", "d_over_r0 = -1"),
        (
            "[telescope]\npupil_pixels = 120\n[lantern]\npupil_pixels = 50\n",
            "a divisor of telescope.pupil_pixels = 120",
        ),
        ("[ncpa]\nnolls = [4, 5]\nrad = [0.3]\n", ""),
        (
            "[[lantern.networks_at_photons]]\nphotons = 0.0\nnetwork = \"n.npz\"\n",
            "networks_at_photons.photons = 0",
        ),
        (
            "[[lantern.networks_at_photons]]\nphotons = 50.0\nnetwork = \"a.npz\"\n[[lantern.networks_at_photons]]\nphotons = 50.0\nnetwork = \"b.npz\"\n",
            "one network a photon level",
        ),
        ("[lantern]\nphotons = 200.0\nphoton_share = 1.0\n", "photon_share = 1"),
    ] {
        let path = dir.join("s.toml");
        std::fs::write(&path, text).unwrap();
        match Scenario::load(&path) {
            Err(e) => {
                let message = e.to_string();
                assert!(message.contains("s.toml") && message.contains(expected), "{message}");
                assert!(!message.contains('\n'), "{message}");
            }
            // The NCPA's shape is checked where it meets the pupil.
            Ok(s) => assert!(expected.is_empty() && s.ncpa.nolls.len() != s.ncpa.rad.len()),
        }
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

/// A per-level network's path is read relative to the scenario's folder, as the others.
#[test]
fn per_level_networks_are_relative_to_the_scenario() {
    let dir = std::env::temp_dir().join(format!("lantern-scenario-nets-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("s.toml");
    std::fs::write(
        &path,
        "[[lantern.networks_at_photons]]\nphotons = 50.0\nnetwork = \"n50.npz\"\n",
    )
    .unwrap();
    let scenario = Scenario::load(&path).unwrap();
    let at = &scenario.lantern.networks_at_photons;
    assert_eq!((at.len(), at[0].photons), (1, 50.0));
    assert_eq!(at[0].network, dir.join("n50.npz"));
    std::fs::remove_dir_all(&dir).unwrap();
}

/// The paper's code gives r0 at hcipy's 500 nm reference; r0 grows as `lambda^(6/5)`, so its
/// D/r0 = 64 is 16.5 at the 1.55 um sensing wavelength, and the screen's phase variance at the
/// sensing wavelength is what `D / r0` there gives (Noll 1976: 1.0299 (D/r0)^(5/3) over the pupil,
/// for an infinite outer scale).
#[test]
fn d_over_r0_is_given_at_the_reference_wavelength() {
    let scenario = Scenario::default();
    let telescope = scenario.telescope;
    assert_eq!(scenario.turbulence.r0_wavelength_m, 500e-9);
    let sensing = scenario.turbulence.d_over_r0_at_sensing(&telescope, 64.0).unwrap();
    let expected = 64.0 / (1.55f64 / 0.5).powf(1.2);
    assert!(
        (sensing - expected).abs() < 1e-12 && (sensing - 16.46).abs() < 0.01,
        "{sensing}"
    );
    let spec = scenario.turbulence.screen(&telescope, 64.0).unwrap();
    assert!((telescope.diameter_m / spec.r0_m - sensing).abs() < 1e-12);
    let mut at_sensing = scenario.turbulence.clone();
    at_sensing.r0_wavelength_m = telescope.wavelength_m;
    assert_eq!(at_sensing.d_over_r0_at_sensing(&telescope, 64.0).unwrap(), 64.0);
    at_sensing.r0_wavelength_m = -1.0;
    assert!(at_sensing.screen(&telescope, 64.0).is_err());
}
