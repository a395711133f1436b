//! The lantern-model `.npz` file (design.md): `pupil_amplitude` float64 `[P, P]`, `modes`
//! float64 `[M, P, P]`, `to_ports` complex128 `[N, P*P]`, optional `wavelength_m` float64 scalar.
//! Port intensities are `|to_ports @ (pupil_amplitude * exp(i sum_m a_m modes[m])).ravel()|^2`.

use std::path::Path;

use num_complex::Complex64 as C64;

use crate::array_io::{Array, NpzOut, NpzReader};
use crate::error::{ModelError, Result};
use crate::lantern_model::LanternModel;

/// Writes `model` in the lantern-model format.
pub fn save_model(model: &LanternModel, path: &Path) -> Result<()> {
    let p = model.pupil_pixels();
    let mut out = NpzOut::create(path)?;
    out.add("pupil_amplitude", &[p, p], model.pupil_amplitude())?;
    out.add("modes", &[model.n_modes(), p, p], model.modes())?;
    out.add("to_ports", &[model.n_ports(), p * p], &model.to_ports())?;
    if let Some(w) = model.wavelength_m() {
        out.add("wavelength_m", &[], &[w])?;
    }
    out.finish()
}

/// Reads a lantern-model file, validating names, dtypes, shapes and finiteness.
pub fn load_model(path: &Path) -> Result<LanternModel> {
    let origin = path.display().to_string();
    let mut npz = NpzReader::open(path)?;
    let amplitude: Array<f64> = npz.required("pupil_amplitude", "float64 [P, P]")?;
    amplitude.require_shape(&origin, "pupil_amplitude", &[None, None])?;
    let p = amplitude.shape[0];
    if amplitude.shape[1] != p {
        return Err(ModelError::Shape {
            origin,
            array: "pupil_amplitude".into(),
            found: amplitude.shape,
            expected: "a square [P, P]".into(),
        });
    }
    let modes: Array<f64> = npz.required("modes", "float64 [M, P, P]")?;
    modes.require_shape(&origin, "modes", &[None, Some(p), Some(p)])?;
    let to_ports: Array<C64> = npz.required("to_ports", "complex128 [N, P*P]")?;
    to_ports.require_shape(&origin, "to_ports", &[None, Some(p * p)])?;
    let wavelength: Option<Array<f64>> = npz.optional("wavelength_m")?;
    let wavelength_m = match wavelength {
        None => None,
        Some(w) if w.data.len() == 1 && w.data[0] > 0.0 && w.data[0].is_finite() => Some(w.data[0]),
        Some(w) if w.data.len() == 1 => {
            return Err(ModelError::Values {
                origin,
                array: "wavelength_m".into(),
                problem: format!("is {}, expected a finite wavelength > 0 (m)", w.data[0]),
            });
        }
        Some(w) => {
            return Err(ModelError::Shape {
                origin,
                array: "wavelength_m".into(),
                found: w.shape,
                expected: "a scalar".into(),
            });
        }
    };
    for (name, a) in [("pupil_amplitude", &amplitude), ("modes", &modes)] {
        a.require_finite(&origin, name)?;
    }
    to_ports.require_finite(&origin, "to_ports")?;
    if !amplitude.data.iter().any(|&a| a > 0.0) {
        return Err(ModelError::Values {
            origin,
            array: "pupil_amplitude".into(),
            problem: "is <= 0 everywhere, expected a pupil that transmits light".into(),
        });
    }
    LanternModel::from_ports(p, amplitude.data, modes.data, to_ports.data, wavelength_m)
        .map_err(|e| e.with_origin(&origin))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Writes a model file of 2 x 2 pupil pixels with `modes` modes and `ports` ports.
    fn write(path: &Path, amplitude: [f64; 4], modes: usize, ports: usize, wavelength_m: f64) {
        let mut out = NpzOut::create(path).unwrap();
        out.add("pupil_amplitude", &[2, 2], &amplitude).unwrap();
        out.add("modes", &[modes, 2, 2], &vec![0.5; modes * 4]).unwrap();
        out.add("to_ports", &[ports, 4], &vec![C64::new(0.5, 0.0); ports * 4])
            .unwrap();
        out.add("wavelength_m", &[], &[wavelength_m]).unwrap();
        out.finish().unwrap();
    }

    #[test]
    fn impossible_models_are_refused_naming_the_file_and_the_array() {
        let dir = std::env::temp_dir().join(format!("lantern-model-file-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("m.npz");
        let refusal = |amplitude, modes, ports, wavelength_m| {
            write(&path, amplitude, modes, ports, wavelength_m);
            load_model(&path).unwrap_err().to_string()
        };
        let ok = [1.0, 1.0, 0.0, 1.0];
        for (err, array) in [
            (
                refusal([0.0, -1.0, 0.0, -0.5], 1, 1, 1.55e-6),
                "`pupil_amplitude` is <= 0 everywhere",
            ),
            (refusal(ok, 0, 1, 1.55e-6), "`modes`"),
            (refusal(ok, 1, 0, 1.55e-6), "`to_ports`"),
            (refusal(ok, 1, 1, -1.0), "`wavelength_m` is -1"),
        ] {
            assert!(err.contains("m.npz") && err.contains(array), "{err}");
        }
        write(&path, ok, 1, 1, 1.55e-6);
        assert_eq!(load_model(&path).unwrap().n_ports(), 1);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
