//! Port photometry on camera frames of the lantern's output face: port positions found on a
//! reference frame (the mean frame) as the `N` brightest peaks at least two aperture radii
//! apart and 5 robust sigmas above the frame's median, refined to their background-subtracted centroid (or given); each port's flux is the
//! sum over a circular aperture minus the aperture's area times the median of a background
//! annulus.

use serde::{Deserialize, Serialize};

use crate::error::{CalibError, Result};

/// Frames `[Q, H, W]`, row-major.
#[derive(Debug, Clone)]
pub struct Frames {
    pub count: usize,
    pub height: usize,
    pub width: usize,
    pub data: Vec<f64>,
}

/// Aperture and annulus radii in pixels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Apertures {
    pub aperture_px: f64,
    pub annulus_inner_px: f64,
    pub annulus_outer_px: f64,
}

/// A port centre in pixels (`x` along a row, `y` down the rows).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PortPosition {
    pub x: f64,
    pub y: f64,
}

fn photometry_error(origin: &str, message: String) -> CalibError {
    CalibError::Photometry {
        origin: origin.into(),
        message,
    }
}

impl Frames {
    /// Checks the shape and finiteness.
    pub fn new(origin: &str, shape: &[usize], data: Vec<f64>) -> Result<Self> {
        if shape.len() != 3 || shape.contains(&0) {
            return Err(photometry_error(
                origin,
                format!("frames have shape {shape:?}, expected [Q, H, W]"),
            ));
        }
        let count = shape.iter().try_fold(1usize, |n, &s| n.checked_mul(s));
        if count != Some(data.len()) {
            return Err(photometry_error(
                origin,
                format!(
                    "frames of shape {shape:?} hold {} values, expected Q x H x W",
                    data.len()
                ),
            ));
        }
        if let Some(i) = data.iter().position(|v| !v.is_finite()) {
            return Err(photometry_error(
                origin,
                format!("frames hold a non-finite value at flat index {i}"),
            ));
        }
        Ok(Self {
            count: shape[0],
            height: shape[1],
            width: shape[2],
            data,
        })
    }

    fn frame(&self, q: usize) -> &[f64] {
        let size = self.height * self.width;
        &self.data[q * size..(q + 1) * size]
    }

    /// The mean frame.
    pub fn mean(&self) -> Vec<f64> {
        let size = self.height * self.width;
        let mut mean = vec![0.0; size];
        for q in 0..self.count {
            for (m, v) in mean.iter_mut().zip(self.frame(q)) {
                *m += v / self.count as f64;
            }
        }
        mean
    }

    /// Pixels `(index, distance^2)` within `outer` of `centre` and beyond `inner`.
    fn ring(&self, centre: PortPosition, inner: f64, outer: f64) -> Vec<usize> {
        let (x0, x1) = (
            (centre.x - outer).floor().max(0.0) as usize,
            ((centre.x + outer).ceil() as usize).min(self.width - 1),
        );
        let (y0, y1) = (
            (centre.y - outer).floor().max(0.0) as usize,
            ((centre.y + outer).ceil() as usize).min(self.height - 1),
        );
        (y0..=y1)
            .flat_map(|y| (x0..=x1).map(move |x| (x, y)))
            .filter(|&(x, y)| {
                let r2 = (x as f64 - centre.x).powi(2) + (y as f64 - centre.y).powi(2);
                r2 <= outer * outer && r2 >= inner * inner
            })
            .map(|(x, y)| y * self.width + x)
            .collect()
    }
}

impl Apertures {
    /// Checks `0 < aperture <= inner < outer`.
    pub fn validated(self) -> Result<Self> {
        let ok = self.aperture_px > 0.0
            && self.annulus_inner_px >= self.aperture_px
            && self.annulus_outer_px > self.annulus_inner_px
            && self.annulus_outer_px.is_finite();
        if ok {
            Ok(self)
        } else {
            Err(photometry_error(
                "apertures",
                format!("radii {self:?} must satisfy 0 < aperture <= annulus inner < annulus outer"),
            ))
        }
    }
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    if v.is_empty() { 0.0 } else { v[v.len() / 2] }
}

/// Background-subtracted flux of `frame` at `centre`, and the aperture's pixels.
fn flux(frames: &Frames, frame: &[f64], centre: PortPosition, apertures: Apertures) -> f64 {
    let aperture = frames.ring(centre, 0.0, apertures.aperture_px);
    let annulus = frames.ring(centre, apertures.annulus_inner_px, apertures.annulus_outer_px);
    let background = median(annulus.iter().map(|&i| frame[i]).collect());
    aperture.iter().map(|&i| frame[i] - background).sum()
}

/// The `n` ports on the mean frame, in raster order (by row, then column, of their centres).
pub fn find_ports(origin: &str, frames: &Frames, n: usize, apertures: Apertures) -> Result<Vec<PortPosition>> {
    let reference = frames.mean();
    let separation = 2.0 * apertures.aperture_px;
    // A port is brighter than the frame's median by 5 robust sigmas (and 1e-3 of the peak).
    let level = median(reference.clone());
    let mad = 1.4826 * median(reference.iter().map(|v| (v - level).abs()).collect());
    let peak = reference.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let threshold = level + (5.0 * mad).max(1e-3 * (peak - level));
    let mut order: Vec<usize> = (0..reference.len()).collect();
    order.sort_by(|&a, &b| reference[b].total_cmp(&reference[a]));
    let mut peaks: Vec<PortPosition> = Vec::with_capacity(n);
    for i in order {
        if peaks.len() == n || reference[i] <= threshold {
            break;
        }
        let p = PortPosition {
            x: (i % frames.width) as f64,
            y: (i / frames.width) as f64,
        };
        if peaks.iter().all(|q| (q.x - p.x).hypot(q.y - p.y) >= separation) {
            peaks.push(p);
        }
    }
    if peaks.len() < n {
        return Err(photometry_error(
            origin,
            format!(
                "found {} ports (peaks {separation} px apart, 5 robust sigmas above the median), expected {n}",
                peaks.len()
            ),
        ));
    }
    let mut ports: Vec<PortPosition> = peaks
        .into_iter()
        .map(|p| {
            let pixels = frames.ring(p, 0.0, apertures.aperture_px);
            let annulus = frames.ring(p, apertures.annulus_inner_px, apertures.annulus_outer_px);
            let background = median(annulus.iter().map(|&i| reference[i]).collect());
            let weights: Vec<f64> = pixels.iter().map(|&i| (reference[i] - background).max(0.0)).collect();
            let total: f64 = weights.iter().sum();
            if total <= 0.0 {
                return p;
            }
            let (mut x, mut y) = (0.0, 0.0);
            for (&i, w) in pixels.iter().zip(&weights) {
                x += w * (i % frames.width) as f64;
                y += w * (i / frames.width) as f64;
            }
            PortPosition {
                x: x / total,
                y: y / total,
            }
        })
        .collect();
    ports.sort_by(|a, b| a.y.round().total_cmp(&b.y.round()).then(a.x.total_cmp(&b.x)));
    Ok(ports)
}

/// Port intensities `[Q x N]`: each frame's background-subtracted aperture flux per port.
pub fn extract(origin: &str, frames: &Frames, ports: &[PortPosition], apertures: Apertures) -> Result<Vec<f64>> {
    if ports.is_empty() {
        return Err(photometry_error(origin, "no port positions".into()));
    }
    if let Some((i, p)) = ports.iter().enumerate().find(|(_, p)| {
        !(p.x.is_finite() && p.y.is_finite() && p.x >= 0.0 && p.y >= 0.0)
            || p.x > (frames.width - 1) as f64
            || p.y > (frames.height - 1) as f64
    }) {
        return Err(photometry_error(
            origin,
            format!(
                "port {i} at ({}, {}) lies outside the {} x {} frame",
                p.x, p.y, frames.width, frames.height
            ),
        ));
    }
    Ok((0..frames.count)
        .flat_map(|q| ports.iter().map(move |&p| flux(frames, frames.frame(q), p, apertures)))
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gaussian_spots_on_a_background_are_found_and_measured() {
        let (h, w) = (40, 50);
        let truth = [(10.3, 8.7, 100.0), (30.0, 9.2, 50.0), (20.6, 28.1, 75.0)];
        let sigma = 1.2f64;
        let frames: Vec<f64> = (0..2)
            .flat_map(|q| {
                (0..h * w).map(move |i| {
                    let (x, y) = ((i % w) as f64, (i / w) as f64);
                    5.0 + truth
                        .iter()
                        .map(|(cx, cy, f)| {
                            let scale = if q == 0 { 1.0 } else { 2.0 };
                            scale * f / (2.0 * std::f64::consts::PI * sigma * sigma)
                                * (-((x - cx).powi(2) + (y - cy).powi(2)) / (2.0 * sigma * sigma)).exp()
                        })
                        .sum::<f64>()
                })
            })
            .collect();
        let frames = Frames::new("test", &[2, h, w], frames).unwrap();
        let apertures = Apertures {
            aperture_px: 5.0,
            annulus_inner_px: 7.0,
            annulus_outer_px: 10.0,
        }
        .validated()
        .unwrap();
        let ports = find_ports("test", &frames, 3, apertures).unwrap();
        // Raster order: the two upper spots left to right, then the lower one.
        for (p, (x, y, _)) in ports.iter().zip([truth[0], truth[1], truth[2]]) {
            assert!((p.x - x).hypot(p.y - y) < 0.1, "{p:?} vs ({x}, {y})");
        }
        let y = extract("test", &frames, &ports, apertures).unwrap();
        for (q, scale) in [(0, 1.0), (1, 2.0)] {
            for (k, (_, _, f)) in truth.iter().enumerate() {
                let got = y[q * 3 + k];
                assert!((got - scale * f).abs() < 0.01 * scale * f, "{got} vs {}", scale * f);
            }
        }
        assert!(find_ports("test", &frames, 5, apertures).is_err());
    }

    #[test]
    fn frames_whose_data_is_not_q_h_w_are_refused() {
        for shape in [[2, 3, 4], [1 << 62, 4, 4]] {
            let err = Frames::new("cube.fits", &shape, vec![0.0; 12]).unwrap_err().to_string();
            assert!(err.contains("cube.fits") && err.contains("hold 12 values"), "{err}");
        }
        assert!(Frames::new("cube.fits", &[1, 3, 4], vec![0.0; 12]).is_ok());
    }
}
