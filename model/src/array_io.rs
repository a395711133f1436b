//! Reading and writing NumPy `.npy` and `.npz` arrays (NumPy's own format, so Python users open
//! the files directly), with validation of dtype, shape and finiteness at the boundary.
//!
//! Arrays come back row-major (C order) whatever order they were stored in.

use std::fs::File;
use std::io::{BufReader, BufWriter, Read, Seek, Write};
use std::path::{Path, PathBuf};

use npyz::npz::{NpzArchive, NpzWriter};
use npyz::{DType, NpyFile, Order, TypeChar, WriterBuilder};
use num_complex::Complex64 as C64;

use crate::error::{ModelError, Result};

/// A row-major array with its shape.
#[derive(Debug, Clone, PartialEq)]
pub struct Array<T> {
    pub shape: Vec<usize>,
    pub data: Vec<T>,
}

/// The element types we exchange: float64 and complex128.
pub trait Element: npyz::Deserialize + npyz::Serialize + npyz::AutoSerialize + Copy + Default {
    /// NumPy's name of the dtype.
    const NUMPY_NAME: &'static str;
    /// Whether a stored dtype is this one.
    fn accepts(dtype: &DType) -> bool;
    /// Whether the value is finite.
    fn is_finite(&self) -> bool;
}

impl Element for f64 {
    const NUMPY_NAME: &'static str = "float64";
    fn accepts(dtype: &DType) -> bool {
        matches!(dtype, DType::Plain(t) if t.type_char() == TypeChar::Float && t.size_field() == 8)
    }
    fn is_finite(&self) -> bool {
        f64::is_finite(*self)
    }
}

impl Element for f32 {
    const NUMPY_NAME: &'static str = "float32";
    fn accepts(dtype: &DType) -> bool {
        matches!(dtype, DType::Plain(t) if t.type_char() == TypeChar::Float && t.size_field() == 4)
    }
    fn is_finite(&self) -> bool {
        f32::is_finite(*self)
    }
}

impl Element for C64 {
    const NUMPY_NAME: &'static str = "complex128";
    fn accepts(dtype: &DType) -> bool {
        matches!(dtype, DType::Plain(t) if t.type_char() == TypeChar::Complex && t.size_field() == 16)
    }
    fn is_finite(&self) -> bool {
        self.re.is_finite() && self.im.is_finite()
    }
}

fn io_error(path: &Path, source: std::io::Error) -> ModelError {
    ModelError::Io {
        path: path.to_path_buf(),
        source,
    }
}

impl<T: Element> Array<T> {
    /// Checks the rank and the sizes (`None` accepts any size on that axis).
    pub fn require_shape(&self, origin: &str, array: &str, expected: &[Option<usize>]) -> Result<()> {
        let ok = self.shape.len() == expected.len()
            && self.shape.iter().zip(expected).all(|(s, e)| e.is_none_or(|e| *s == e));
        if ok {
            return Ok(());
        }
        let dims: Vec<String> = expected
            .iter()
            .enumerate()
            .map(|(i, e)| {
                e.map_or_else(
                    || ["S", "M", "N", "Q"].get(i).unwrap_or(&"*").to_string(),
                    |v| v.to_string(),
                )
            })
            .collect();
        Err(ModelError::Shape {
            origin: origin.into(),
            array: array.into(),
            found: self.shape.clone(),
            expected: format!("[{}]", dims.join(", ")),
        })
    }

    /// Checks that every value is finite.
    pub fn require_finite(&self, origin: &str, array: &str) -> Result<()> {
        match self.data.iter().position(|v| !v.is_finite()) {
            None => Ok(()),
            Some(index) => Err(ModelError::NonFinite {
                origin: origin.into(),
                array: array.into(),
                index,
            }),
        }
    }
}

fn read_npy_file<T: Element, R: Read>(npy: NpyFile<R>, path: &Path, array: &str) -> Result<Array<T>> {
    let dtype = npy.dtype();
    if !T::accepts(&dtype) {
        return Err(ModelError::DType {
            path: path.to_path_buf(),
            array: array.into(),
            found: dtype.descr(),
            expected: T::NUMPY_NAME.into(),
        });
    }
    let shape: Vec<usize> = npy.shape().iter().map(|&s| s as usize).collect();
    if element_count::<T>(npy.shape()).is_none() {
        return Err(ModelError::Shape {
            origin: path.display().to_string(),
            array: array.into(),
            found: shape,
            expected: "dimensions whose product fits in memory".into(),
        });
    }
    let order = npy.order();
    let data: Vec<T> = npy.into_vec().map_err(|e| io_error(path, e))?;
    let data = if order == Order::Fortran && shape.len() > 1 {
        fortran_to_c(&data, &shape)
    } else {
        data
    };
    Ok(Array { shape, data })
}

/// The number of elements of an array of `shape`, `None` when its bytes would not fit in memory.
fn element_count<T>(shape: &[u64]) -> Option<usize> {
    let count = shape
        .iter()
        .try_fold(1usize, |n, &s| n.checked_mul(usize::try_from(s).ok()?))?;
    let bytes = count.checked_mul(std::mem::size_of::<T>())?;
    (bytes <= isize::MAX as usize).then_some(count)
}

/// Reorders a Fortran-order (column-major) buffer into C order.
fn fortran_to_c<T: Copy + Default>(data: &[T], shape: &[usize]) -> Vec<T> {
    let mut out = vec![T::default(); data.len()];
    let rank = shape.len();
    let mut index = vec![0usize; rank];
    for value in data {
        // `index` runs through the array in Fortran order: first axis fastest.
        let mut c_offset = 0;
        for axis in 0..rank {
            c_offset = c_offset * shape[axis] + index[axis];
        }
        out[c_offset] = *value;
        for axis in 0..rank {
            index[axis] += 1;
            if index[axis] < shape[axis] {
                break;
            }
            index[axis] = 0;
        }
    }
    out
}

/// Reads a `.npy` file of element type `T`; `array` names it in errors.
pub fn read_npy<T: Element>(path: &Path, array: &str) -> Result<Array<T>> {
    let file = File::open(path).map_err(|e| io_error(path, e))?;
    let npy = NpyFile::new(BufReader::new(file)).map_err(|e| io_error(path, e))?;
    read_npy_file(npy, path, array)
}

/// Writes a `.npy` file.
pub fn write_npy<T: Element>(path: &Path, shape: &[usize], data: &[T]) -> Result<()> {
    let file = File::create(path).map_err(|e| io_error(path, e))?;
    write_array(BufWriter::new(file), shape, data).map_err(|e| io_error(path, e))
}

fn write_array<T: Element, W: Write>(w: W, shape: &[usize], data: &[T]) -> std::io::Result<()> {
    assert_eq!(shape.iter().product::<usize>(), data.len(), "shape and data length");
    let shape: Vec<u64> = shape.iter().map(|&s| s as u64).collect();
    let mut writer = npyz::WriteOptions::new()
        .default_dtype()
        .shape(&shape)
        .writer(w)
        .begin_nd()?;
    writer.extend(data.iter().copied())?;
    writer.finish()
}

/// An `.npz` archive open for reading.
pub struct NpzReader {
    path: PathBuf,
    archive: NpzArchive<BufReader<File>>,
}

impl NpzReader {
    /// Opens an archive.
    pub fn open(path: &Path) -> Result<Self> {
        let archive = NpzArchive::open(path).map_err(|e| io_error(path, e))?;
        Ok(Self {
            path: path.to_path_buf(),
            archive,
        })
    }

    /// The archive's path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Reads array `name`, `None` if absent.
    pub fn optional<T: Element>(&mut self, name: &str) -> Result<Option<Array<T>>> {
        let path = self.path.clone();
        match self.archive.by_name(name).map_err(|e| io_error(&path, e))? {
            None => Ok(None),
            Some(npy) => read_npy_file(npy, &path, name).map(Some),
        }
    }

    /// Reads array `name`, an error naming `expected` if absent.
    pub fn required<T: Element>(&mut self, name: &str, expected: &str) -> Result<Array<T>> {
        self.optional(name)?.ok_or_else(|| ModelError::MissingArray {
            path: self.path.clone(),
            array: name.into(),
            expected: expected.into(),
        })
    }
}

/// An `.npz` archive being written.
pub struct NpzOut<W: Write + Seek> {
    path: PathBuf,
    writer: NpzWriter<W>,
}

impl NpzOut<BufWriter<File>> {
    /// Creates (or truncates) an archive.
    pub fn create(path: &Path) -> Result<Self> {
        let writer = NpzWriter::create(path).map_err(|e| io_error(path, e))?;
        Ok(Self {
            path: path.to_path_buf(),
            writer,
        })
    }
}

impl<W: Write + Seek> NpzOut<W> {
    /// Adds array `name`.
    pub fn add<T: Element>(&mut self, name: &str, shape: &[usize], data: &[T]) -> Result<()> {
        let path = self.path.clone();
        let options = npyz::zip::write::FileOptions::default().compression_method(npyz::zip::CompressionMethod::Stored);
        let shape_u64: Vec<u64> = shape.iter().map(|&s| s as u64).collect();
        assert_eq!(
            shape.iter().product::<usize>(),
            data.len(),
            "shape and data length of {name}"
        );
        let mut writer = self
            .writer
            .array::<T>(name, options)
            .map_err(|e| io_error(&path, e))?
            .default_dtype()
            .shape(&shape_u64)
            .begin_nd()
            .map_err(|e| io_error(&path, e))?;
        writer.extend(data.iter().copied()).map_err(|e| io_error(&path, e))?;
        writer.finish().map_err(|e| io_error(&path, e))
    }

    /// Finishes the archive.
    pub fn finish(mut self) -> Result<()> {
        let path = self.path.clone();
        self.writer
            .zip_writer()
            .finish()
            .map_err(|e| io_error(&path, e.into()))?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fortran_order_is_reordered_to_c() {
        // A 2 x 3 array [[0, 1, 2], [3, 4, 5]] stored column-major is 0 3 1 4 2 5.
        let f = [0, 3, 1, 4, 2, 5];
        assert_eq!(fortran_to_c(&f, &[2, 3]), vec![0, 1, 2, 3, 4, 5]);
    }

    /// A version 1.0 `.npy` file with header `dict` and the raw `data` after it.
    fn npy_bytes(dict: &str, data: &[u8]) -> Vec<u8> {
        let mut header = format!("{dict}\n");
        while (10 + header.len()) % 64 != 0 {
            header.insert(header.len() - 1, ' ');
        }
        let mut bytes = b"\x93NUMPY\x01\x00".to_vec();
        bytes.extend((header.len() as u16).to_le_bytes());
        bytes.extend(header.bytes());
        bytes.extend(data);
        bytes
    }

    #[test]
    fn a_shape_whose_product_overflows_is_refused() {
        let dir = std::env::temp_dir().join(format!("lantern-io-overflow-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("huge.npy");
        let dict = "{'descr': '<f8', 'fortran_order': False, 'shape': (4294967296, 4294967296), }";
        std::fs::write(&p, npy_bytes(dict, &[])).unwrap();
        let err = read_npy::<f64>(&p, "frames").unwrap_err().to_string();
        assert!(err.contains("huge.npy") && err.contains("`frames`"), "{err}");
        assert!(err.contains("fits in memory"), "{err}");
        // The same header with a product that fits reads the data that follows it.
        let dict = "{'descr': '<f8', 'fortran_order': False, 'shape': (1, 2), }";
        std::fs::write(&p, npy_bytes(dict, &[0; 16])).unwrap();
        assert_eq!(read_npy::<f64>(&p, "frames").unwrap().data, vec![0.0, 0.0]);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn npy_and_npz_round_trip() {
        let dir = std::env::temp_dir().join(format!("lantern-io-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("a.npy");
        write_npy(&p, &[2, 2], &[1.0, 2.0, 3.0, f64::NAN]).unwrap();
        let a: Array<f64> = read_npy(&p, "a").unwrap();
        assert_eq!(a.shape, vec![2, 2]);
        assert!(a.require_finite("a.npy", "a").is_err());
        assert!(matches!(read_npy::<C64>(&p, "a"), Err(ModelError::DType { .. })));
        let z = dir.join("b.npz");
        let mut out = NpzOut::create(&z).unwrap();
        out.add("c", &[3], &[C64::new(1.0, -1.0), C64::new(0.0, 2.0), C64::default()])
            .unwrap();
        out.add("s", &[], &[1.5e-6]).unwrap();
        out.finish().unwrap();
        let mut r = NpzReader::open(&z).unwrap();
        let c: Array<C64> = r.required("c", "complex128 [3]").unwrap();
        assert_eq!(c.data[1], C64::new(0.0, 2.0));
        let s: Array<f64> = r.required("s", "scalar").unwrap();
        assert!(s.shape.is_empty() && s.data == vec![1.5e-6]);
        assert!(matches!(
            r.required::<f64>("missing", "x"),
            Err(ModelError::MissingArray { .. })
        ));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
