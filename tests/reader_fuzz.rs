//! Every reader of user files, fed valid files truncated at a random point or with random bytes
//! overwritten or flipped: it returns an error (truncated binary files always), never panics, and
//! what it accepts is consistent (an array's shape matches its data).

use std::path::{Path, PathBuf};

use lantern_calib::NeuralReconstructor;
use lantern_calib::fits::read_fits;
use lantern_calib::network_training::initial_network;
use lantern_calib::photometry::Frames;
use lantern_design::{DesignConfig, LanternDesign};
use lantern_loop::Scenario;
use lantern_model::Reconstructor;
use lantern_model::array_io::NpzOut;
use lantern_model::array_io::{read_npy, write_npy};
use lantern_model::bpm_basis::load_basis;
use lantern_model::lantern_geometry::LanternGeometry;
use lantern_model::model_file::{load_model, save_model};
use lantern_model::{C64, LanternModel};
use proptest::prelude::*;
use proptest::sample::Index;

/// How a valid file is damaged.
#[derive(Debug, Clone)]
enum Damage {
    /// Cut before this byte.
    Truncate(Index),
    /// These bytes replaced.
    Overwrite(Vec<(Index, u8)>),
    /// One bit of each of these bytes flipped.
    Flip(Vec<(Index, u8)>),
}

impl Damage {
    fn apply(&self, valid: &[u8]) -> Vec<u8> {
        let mut bytes = valid.to_vec();
        match self {
            Self::Truncate(at) => bytes.truncate(at.index(valid.len())),
            Self::Overwrite(edits) => edits.iter().for_each(|(at, b)| bytes[at.index(valid.len())] = *b),
            Self::Flip(edits) => edits
                .iter()
                .for_each(|(at, bit)| bytes[at.index(valid.len())] ^= 1 << bit),
        }
        bytes
    }

    fn truncates(&self) -> bool {
        matches!(self, Self::Truncate(_))
    }
}

fn damage() -> impl Strategy<Value = Damage> {
    let edits = |values: BoxedStrategy<u8>| proptest::collection::vec((any::<Index>(), values), 1..6);
    prop_oneof![
        any::<Index>().prop_map(Damage::Truncate),
        edits(any::<u8>().boxed()).prop_map(Damage::Overwrite),
        edits((0u8..8).boxed()).prop_map(Damage::Flip),
    ]
}

fn config() -> ProptestConfig {
    ProptestConfig {
        cases: 1000,
        failure_persistence: None,
        // The same cases on every run (a new seed finds new damage: change it to search more).
        rng_seed: proptest::test_runner::RngSeed::Fixed(1),
        ..ProptestConfig::default()
    }
}

/// A scratch folder of this test binary.
fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("lantern-fuzz-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// `valid`, damaged, written to `at`.
fn write_damaged(at: &Path, valid: &[u8], damage: &Damage) {
    std::fs::write(at, damage.apply(valid)).unwrap();
}

/// The valid file that `valid` writes in the scratch folder `folder`, damaged and written there as
/// `file`; its path.
fn damaged(folder: &str, file: &str, valid: impl FnOnce(&Path) -> Vec<u8>, damage: &Damage) -> PathBuf {
    let dir = scratch(folder);
    let path = dir.join(file);
    write_damaged(&path, &valid(&dir), damage);
    path
}

/// A reader's verdict on a damaged file: an error that names `file`, or (never for a truncated
/// file) a value that `consistent` accepts.
fn refused_or_consistent<T, E: std::fmt::Display>(
    read: Result<T, E>,
    damage: &Damage,
    file: &str,
    consistent: impl FnOnce(T) -> Result<(), TestCaseError>,
) -> Result<(), TestCaseError> {
    match read {
        Ok(value) => {
            prop_assert!(!damage.truncates());
            consistent(value)
        }
        Err(e) => {
            prop_assert!(e.to_string().contains(file), "{}", e);
            Ok(())
        }
    }
}

fn example(name: &str) -> String {
    std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("examples").join(name)).unwrap()
}

/// A valid `.npy` float64 [2, 3, 4].
fn valid_npy(dir: &Path) -> Vec<u8> {
    let path = dir.join("valid.npy");
    let data: Vec<f64> = (0..24).map(|i| i as f64 * 0.5).collect();
    write_npy(&path, &[2, 3, 4], &data).unwrap();
    std::fs::read(path).unwrap()
}

/// A valid lantern-model `.npz`: 8 x 8 pupil pixels, 2 modes, 3 ports.
fn valid_npz(dir: &Path) -> Vec<u8> {
    let pixels = 64;
    let amplitude: Vec<f64> = (0..pixels).map(|i| if i % 9 == 0 { 0.0 } else { 1.0 }).collect();
    let modes: Vec<f64> = (0..2 * pixels).map(|i| (i as f64 * 0.37).sin()).collect();
    let to_ports: Vec<C64> = (0..3 * pixels)
        .map(|i| C64::new((i as f64 * 0.11).cos(), (i as f64 * 0.23).sin()) * 0.1)
        .collect();
    let model = LanternModel::from_ports(8, amplitude, modes, to_ports, Some(1.55e-6)).unwrap();
    let path = dir.join("valid.npz");
    save_model(&model, &path).unwrap();
    std::fs::read(path).unwrap()
}

/// A valid network `.npz`: 3 ports, a hidden layer of 4, 2 modes.
fn valid_network(dir: &Path) -> Vec<u8> {
    let path = dir.join("valid-net.npz");
    initial_network(&[3, 4, 2], 1).unwrap().save(&path).unwrap();
    std::fs::read(path).unwrap()
}

/// A valid basis `.npz` as `lantern bpm` writes it: 2 fields on a 4 x 4 grid of 1 um pixels.
fn valid_basis(dir: &Path) -> Vec<u8> {
    let path = dir.join("valid-basis.npz");
    let fields: Vec<C64> = (0..32)
        .map(|i| C64::new((i as f64 * 0.3).cos(), (i as f64 * 0.7).sin()))
        .collect();
    let centres = [-1.5, -0.5, 0.5, 1.5];
    let mut out = NpzOut::create(&path).unwrap();
    out.add("fields", &[2, 4, 4], &fields).unwrap();
    out.add("x_um", &[4], &centres).unwrap();
    out.add("y_um", &[4], &centres).unwrap();
    out.add("power_along_z", &[2, 3], &[1.0, 0.99, 0.98, 1.0, 0.99, 0.97])
        .unwrap();
    out.add("z_um", &[3], &[100.0, 50.0, 0.0]).unwrap();
    out.finish().unwrap();
    std::fs::read(path).unwrap()
}

/// A valid FITS cube [2, 3, 4] of float64, its data not padded to a block (the reader does not ask
/// for the padding, so every cut of the file removes data it needs).
fn valid_fits() -> Vec<u8> {
    let cards = [
        format!("{:<8}= {:>20}", "SIMPLE", "T"),
        format!("{:<8}= {:>20}", "BITPIX", -64),
        format!("{:<8}= {:>20}", "NAXIS", 3),
        format!("{:<8}= {:>20}", "NAXIS1", 4),
        format!("{:<8}= {:>20}", "NAXIS2", 3),
        format!("{:<8}= {:>20}", "NAXIS3", 2),
        format!("{:<8}= {:>20}", "BSCALE", 2.0),
        "END".into(),
    ];
    let mut bytes: Vec<u8> = cards.iter().flat_map(|c| format!("{c:<80}").into_bytes()).collect();
    bytes.resize(2880, b' ');
    bytes.extend((0..24).flat_map(|i| (i as f64).to_be_bytes()));
    bytes
}

proptest! {
    #![proptest_config(config())]

    #[test]
    fn damaged_npy_is_refused_or_consistent(damage in damage()) {
        let path = damaged("npy", "damaged.npy", valid_npy, &damage);
        refused_or_consistent(read_npy::<f64>(&path, "frames"), &damage, "damaged.npy", |a| {
            prop_assert_eq!(a.shape.iter().product::<usize>(), a.data.len());
            Ok(())
        })?;
    }

    #[test]
    fn damaged_model_npz_is_refused_or_consistent(damage in damage()) {
        let path = damaged("npz", "damaged.npz", valid_npz, &damage);
        refused_or_consistent(load_model(&path), &damage, "damaged.npz", |model| {
            prop_assert_eq!(model.pupil_amplitude().len(), model.pupil_pixels().pow(2));
            Ok(())
        })?;
    }

    #[test]
    fn damaged_network_npz_is_refused_or_consistent(damage in damage()) {
        let path = damaged("network", "damaged.npz", valid_network, &damage);
        refused_or_consistent(NeuralReconstructor::load(&path), &damage, "damaged.npz", |network| {
            // What it accepts reads a frame of its own width into its own modes.
            let frame = vec![0.1; network.n_ports()];
            if let Ok(c) = network.reconstruct(&frame) {
                prop_assert_eq!(c.len(), network.n_modes());
            }
            Ok(())
        })?;
    }

    #[test]
    fn damaged_basis_npz_is_refused_or_consistent(damage in damage()) {
        let path = damaged("basis", "damaged.npz", valid_basis, &damage);
        refused_or_consistent(load_basis(&path), &damage, "damaged.npz", |basis| {
            prop_assert_eq!(basis.fields.len(), basis.labels.len() * basis.grid.len());
            Ok(())
        })?;
    }

    #[test]
    fn damaged_fits_is_refused_or_consistent(damage in damage()) {
        let path = damaged("fits", "damaged.fits", |_| valid_fits(), &damage);
        refused_or_consistent(read_fits(&path), &damage, "damaged.fits", |image| {
            prop_assert_eq!(image.shape.iter().product::<usize>(), image.data.len());
            // The photometry reader takes what the FITS reader gives, or refuses it.
            let _ = Frames::new("damaged.fits", &image.shape, image.data);
            Ok(())
        })?;
    }

    #[test]
    fn damaged_toml_is_refused_or_read(damage in damage()) {
        let geometry = example("paper-19port.toml");
        let text = String::from_utf8_lossy(&damage.apply(geometry.as_bytes())).into_owned();
        let _ = LanternGeometry::from_toml(&text, "damaged.toml");
        let study = example("design-19port.toml");
        let text = String::from_utf8_lossy(&damage.apply(study.as_bytes())).into_owned();
        let _ = DesignConfig::from_toml(&text, "damaged.toml");
        let design = example("design-19port-best.toml");
        let text = String::from_utf8_lossy(&damage.apply(design.as_bytes())).into_owned();
        let _ = LanternDesign::from_toml(&text, "damaged.toml");
    }

    #[test]
    fn damaged_scenario_is_refused_or_read(damage in damage()) {
        let dir = scratch("scenario");
        let path = dir.join("damaged.toml");
        write_damaged(&path, example("paper-scao.toml").as_bytes(), &damage);
        if let Err(e) = Scenario::load(&path) {
            prop_assert!(e.to_string().contains("damaged.toml"), "{}", e);
        }
    }
}
