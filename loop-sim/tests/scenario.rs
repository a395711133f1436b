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
