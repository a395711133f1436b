//! Helpers shared by the end-to-end tests.

// Each test binary compiles this module and uses only some of it.
#![allow(dead_code)]

use std::path::PathBuf;
use std::process::{Command, Output};

/// Runs the `lantern` binary.
pub fn lantern(args: &[&str]) -> Output {
    lantern_with_env(args, &[])
}

/// Runs the `lantern` binary with environment variables set (`Some`) or removed (`None`).
pub fn lantern_with_env(args: &[&str], env: &[(&str, Option<&str>)]) -> Output {
    let mut command = Command::new(env!("CARGO_BIN_EXE_lantern"));
    command.args(args);
    for &(name, value) in env {
        match value {
            Some(v) => command.env(name, v),
            None => command.env_remove(name),
        };
    }
    command.output().expect("the binary runs")
}

/// The binary run with `args` and then `extra`.
pub fn lantern_then(args: &[&str], extra: &[&str]) -> Output {
    lantern(&[args, extra].concat())
}

/// A fresh scratch folder for one test.
pub fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("lantern-cli-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// One line on stderr, a plain failure exit (not a panic), naming what is given.
pub fn assert_refused(out: &Output, needles: &[&str]) {
    assert_eq!(
        out.status.code(),
        Some(1),
        "stderr: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(err.trim_end().lines().count(), 1, "one line: {err}");
    for n in needles {
        assert!(err.contains(n), "`{err}` should mention `{n}`");
    }
}

/// Shape and values of a `.npy` of element type `T`.
pub fn read_npy<T: npyz::Deserialize>(path: &std::path::Path) -> (Vec<u64>, Vec<T>) {
    let npy = npyz::NpyFile::new(std::fs::File::open(path).unwrap()).unwrap();
    let shape = npy.shape().to_vec();
    (shape, npy.into_vec().unwrap())
}

/// Writes a float64 `.npy`.
pub fn write_f64(path: &std::path::Path, shape: &[u64], data: &[f64]) {
    write_npy(path, shape, data)
}

/// Writes a `.npy` of any element type npyz serialises (float64, complex128, ...).
pub fn write_npy<T: npyz::AutoSerialize + Copy>(path: &std::path::Path, shape: &[u64], data: &[T]) {
    use npyz::WriterBuilder;
    let file = std::fs::File::create(path).unwrap();
    let mut w = npyz::WriteOptions::new()
        .default_dtype()
        .shape(shape)
        .writer(file)
        .begin_nd()
        .unwrap();
    w.extend(data.iter().copied()).unwrap();
    w.finish().unwrap();
}

/// Builds the paper's ideal lantern on `pupil_pixels` pupil pixels into `dir/m.npz`.
pub fn build_model(dir: &std::path::Path, pupil_pixels: usize) -> PathBuf {
    let model = dir.join("m.npz");
    let pixels = pupil_pixels.to_string();
    let out = lantern(&[
        "model",
        "build",
        "--pupil-pixels",
        &pixels,
        "--out",
        model.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    model
}
