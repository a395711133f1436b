//! A strict reader of a FITS primary HDU (FITS standard 4.0, sections 3-5): 2880-byte blocks of
//! 80-character header cards up to `END`, then the big-endian data array, `NAXIS1` varying
//! fastest (so a cube `NAXIS1 = W, NAXIS2 = H, NAXIS3 = Q` is row-major `[Q, H, W]`), physical
//! values `BZERO + BSCALE * raw`. BITPIX 8 (unsigned), 16, 32 (signed), -32, -64 (IEEE).

use std::path::Path;

use crate::error::{CalibError, Result};

const BLOCK: usize = 2880;
const CARD: usize = 80;

/// An image or cube, shape slowest axis first.
#[derive(Debug, Clone, PartialEq)]
pub struct FitsImage {
    pub shape: Vec<usize>,
    pub data: Vec<f64>,
}

fn fits_error(path: &Path, message: impl Into<String>) -> CalibError {
    CalibError::Fits {
        path: path.to_path_buf(),
        message: message.into(),
    }
}

/// The value of a header card, without comment (strings keep their quotes).
fn card_value(card: &str) -> Option<(&str, &str)> {
    let key = card.get(..8)?.trim_end();
    if card.get(8..10)? != "= " {
        return None;
    }
    let value = card[10..].split('/').next().unwrap_or("").trim();
    Some((key, value))
}

/// Reads the primary HDU of `path`.
pub fn read_fits(path: &Path) -> Result<FitsImage> {
    let bytes = std::fs::read(path).map_err(|e| fits_error(path, e.to_string()))?;
    let mut cards = Vec::new();
    let mut end = None;
    for (i, chunk) in bytes.chunks(CARD).enumerate() {
        let card = std::str::from_utf8(chunk).map_err(|_| fits_error(path, format!("header card {i} is not ASCII")))?;
        if chunk.len() < CARD {
            break;
        }
        if card.starts_with("END") && card[3..].trim().is_empty() {
            end = Some(i);
            break;
        }
        cards.push(card);
    }
    let Some(end) = end else {
        return Err(fits_error(path, "no END card: not a FITS file"));
    };
    if cards.first().and_then(|c| card_value(c)) != Some(("SIMPLE", "T")) {
        return Err(fits_error(path, "the first card is not SIMPLE = T"));
    }
    let number = |key: &str| -> Result<Option<f64>> {
        match cards.iter().filter_map(|c| card_value(c)).find(|(k, _)| *k == key) {
            None => Ok(None),
            Some((_, v)) => v
                .replace('D', "E")
                .parse::<f64>()
                .map(Some)
                .map_err(|_| fits_error(path, format!("{key} = `{v}` is not a number"))),
        }
    };
    let required =
        |key: &str| -> Result<f64> { number(key)?.ok_or_else(|| fits_error(path, format!("{key} is missing"))) };
    let bitpix = required("BITPIX")? as i64;
    let naxis = required("NAXIS")? as usize;
    if naxis == 0 || naxis > 999 {
        return Err(fits_error(path, format!("NAXIS = {naxis}: no data array")));
    }
    let mut shape = Vec::with_capacity(naxis);
    for axis in (1..=naxis).rev() {
        let length = required(&format!("NAXIS{axis}"))?;
        if !(length >= 1.0 && length.fract() == 0.0) {
            return Err(fits_error(
                path,
                format!("NAXIS{axis} = {length} is not a positive length"),
            ));
        }
        shape.push(length as usize);
    }
    let bzero = number("BZERO")?.unwrap_or(0.0);
    let bscale = number("BSCALE")?.unwrap_or(1.0);
    let width: usize = match bitpix {
        8 => 1,
        16 => 2,
        32 | -32 => 4,
        -64 => 8,
        other => {
            return Err(fits_error(
                path,
                format!("BITPIX = {other} is not supported (8, 16, 32, -32, -64)"),
            ));
        }
    };
    let start = (end * CARD / BLOCK + 1) * BLOCK;
    let held = bytes.len().saturating_sub(start);
    let needed = shape.iter().try_fold(width, |n, &s| n.checked_mul(s));
    let Some(stop) = needed.filter(|&n| n <= held).map(|n| start + n) else {
        let message = match needed {
            Some(n) => format!("the data array {shape:?} needs {n} bytes, the file holds {held}"),
            None => format!("the data array {shape:?} is larger than memory can address"),
        };
        return Err(fits_error(path, message));
    };
    let data = bytes[start..stop]
        .chunks_exact(width)
        .map(|b| {
            let raw = match bitpix {
                8 => b[0] as f64,
                16 => i16::from_be_bytes([b[0], b[1]]) as f64,
                32 => i32::from_be_bytes([b[0], b[1], b[2], b[3]]) as f64,
                -32 => f32::from_be_bytes([b[0], b[1], b[2], b[3]]) as f64,
                _ => f64::from_be_bytes([b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]]),
            };
            bzero + bscale * raw
        })
        .collect();
    Ok(FitsImage { shape, data })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A FITS file written by hand: header cards padded to 80 characters and to a block.
    fn write(path: &Path, cards: &[String], data: &[u8]) {
        let mut header: String = cards.iter().map(|c| format!("{c:<80}")).collect();
        header += &format!("{:<80}", "END");
        while header.len() % BLOCK != 0 {
            header.push(' ');
        }
        let mut bytes = header.into_bytes();
        bytes.extend_from_slice(data);
        bytes.resize(bytes.len().div_ceil(BLOCK) * BLOCK, 0);
        std::fs::write(path, bytes).unwrap();
    }

    fn cards(bitpix: i64, extra: &[&str]) -> Vec<String> {
        let mut c = vec![
            format!("{:<8}= {:>20}", "SIMPLE", "T"),
            format!("{:<8}= {:>20}", "BITPIX", bitpix),
            format!("{:<8}= {:>20}", "NAXIS", 3),
            format!("{:<8}= {:>20}", "NAXIS1", 3),
            format!("{:<8}= {:>20}", "NAXIS2", 2),
            format!("{:<8}= {:>20} / frames", "NAXIS3", 2),
        ];
        c.extend(extra.iter().map(|s| s.to_string()));
        c
    }

    #[test]
    fn reads_every_bitpix_with_scaling() {
        let dir = std::env::temp_dir().join(format!("lantern-fits-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("cube.fits");
        let values: Vec<i16> = (0..12).map(|i| i * 100 - 600).collect();
        let data: Vec<u8> = values.iter().flat_map(|v| v.to_be_bytes()).collect();
        write(
            &path,
            &cards(
                16,
                &["BZERO   =                32768", "BSCALE  =                  0.5"],
            ),
            &data,
        );
        let image = read_fits(&path).unwrap();
        assert_eq!(image.shape, vec![2, 2, 3]);
        let want: Vec<f64> = values.iter().map(|&v| 32768.0 + 0.5 * v as f64).collect();
        assert_eq!(image.data, want);
        let floats: Vec<f64> = (0..12).map(|i| i as f64 * 0.25 - 1.0).collect();
        let data: Vec<u8> = floats.iter().flat_map(|v| v.to_be_bytes()).collect();
        write(&path, &cards(-64, &[]), &data);
        assert_eq!(read_fits(&path).unwrap().data, floats);
        let data: Vec<u8> = floats.iter().flat_map(|v| (*v as f32).to_be_bytes()).collect();
        write(&path, &cards(-32, &[]), &data);
        assert_eq!(read_fits(&path).unwrap().data, floats);
        let data: Vec<u8> = (0..12u8).map(|i| i * 20).collect();
        write(&path, &cards(8, &[]), &data);
        assert_eq!(read_fits(&path).unwrap().data[11], 220.0);
        let data: Vec<u8> = (0..12i32).flat_map(|i| (i - 6).to_be_bytes()).collect();
        write(&path, &cards(32, &[]), &data);
        assert_eq!(read_fits(&path).unwrap().data[0], -6.0);
        // Refusals: unsupported BITPIX, truncated data, not FITS.
        write(&path, &cards(64, &[]), &[0; 96]);
        assert!(read_fits(&path).unwrap_err().to_string().contains("BITPIX = 64"));
        write(&path, &cards(-64, &[]), &[]);
        assert!(read_fits(&path).unwrap_err().to_string().contains("needs 96 bytes"));
        let mut huge = cards(-64, &[]);
        huge[4] = format!("{:<8}= {:>20}", "NAXIS2", 1u64 << 62);
        write(&path, &huge, &[0; 96]);
        let err = read_fits(&path).unwrap_err().to_string();
        assert!(err.contains("larger than memory can address"), "{err}");
        std::fs::write(&path, b"hello").unwrap();
        assert!(read_fits(&path).unwrap_err().to_string().contains("END"));
    }
}
