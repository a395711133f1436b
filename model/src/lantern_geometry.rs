//! A photonic lantern's geometry (TOML): a multimode cladding holding single-mode cores, inside a
//! low-index jacket, tapered along its length. Lengths in micrometres, given at the multimode
//! entrance (z = 0); at z the transverse scale is `s(z)` (1 at the entrance, `taper_factor` at
//! the single-mode end, z = length), linear by default.

use serde::{Deserialize, Serialize};

use crate::error::{ModelError, Result};
use crate::grid::Grid;
use crate::toml_errors::describe_toml_error;

/// How the transverse scale grows from the entrance to the single-mode end.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum TaperProfile {
    /// `s(z) = 1 + (F - 1) z / L`.
    #[default]
    Linear,
    /// `s(z) = F^(z / L)`.
    Exponential,
}

/// One single-mode core, at the entrance.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Core {
    pub x_um: f64,
    pub y_um: f64,
    pub radius_um: f64,
}

/// The lantern.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LanternGeometry {
    pub wavelength_um: f64,
    /// Index outside the cladding (the low-index jacket or capillary).
    pub jacket_index: f64,
    /// Index of the multimode region.
    pub cladding_index: f64,
    /// Index of the single-mode cores.
    pub core_index: f64,
    /// Cladding radius at the entrance.
    pub cladding_radius_um: f64,
    pub length_um: f64,
    /// Transverse scale at the single-mode end over that at the entrance.
    pub taper_factor: f64,
    #[serde(default)]
    pub taper: TaperProfile,
    /// Cores at the entrance, one per port.
    pub cores: Vec<Core>,
}

impl LanternGeometry {
    /// Parses and validates a TOML geometry.
    pub fn from_toml(text: &str, origin: &str) -> Result<Self> {
        let geometry: Self = toml::from_str(text)
            .map_err(|e| ModelError::Physics(format!("{origin}: {}", describe_toml_error(text, &e))))?;
        geometry.validated(origin)
    }

    /// Reads and validates a TOML geometry file.
    pub fn load(path: &std::path::Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|source| ModelError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_toml(&text, &path.display().to_string())
    }

    /// The same geometry as TOML.
    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("a geometry serialises")
    }

    /// Whether `other` is the same lantern to within `tolerance`: every index and length equal
    /// to that relative difference (lengths below 1 um to that absolute one), the same taper
    /// profile and the same cores in the same order. Two files written by hand and by a design's
    /// rings differ in their last digits and so in their cache keys, not in their light.
    pub fn same_lantern(&self, other: &Self, tolerance: f64) -> bool {
        let close = |a: f64, b: f64| (a - b).abs() <= tolerance * a.abs().max(b.abs()).max(1.0);
        let scalars = [
            (self.wavelength_um, other.wavelength_um),
            (self.jacket_index, other.jacket_index),
            (self.cladding_index, other.cladding_index),
            (self.core_index, other.core_index),
            (self.cladding_radius_um, other.cladding_radius_um),
            (self.length_um, other.length_um),
            (self.taper_factor, other.taper_factor),
        ];
        self.taper == other.taper
            && self.cores.len() == other.cores.len()
            && scalars.iter().all(|&(a, b)| close(a, b))
            && self
                .cores
                .iter()
                .zip(&other.cores)
                .all(|(a, b)| close(a.x_um, b.x_um) && close(a.y_um, b.y_um) && close(a.radius_um, b.radius_um))
    }

    /// Checks what would make the lantern unphysical: bad numbers, indices that guide nothing,
    /// a core outside the cladding, overlapping cores.
    pub fn validated(self, origin: &str) -> Result<Self> {
        let bad = |what: String| Err(ModelError::Physics(format!("{origin}: {what}")));
        for (name, v) in [
            ("wavelength_um", self.wavelength_um),
            ("jacket_index", self.jacket_index),
            ("cladding_radius_um", self.cladding_radius_um),
            ("length_um", self.length_um),
            ("taper_factor", self.taper_factor),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return bad(format!("{name} = {v} must be a finite number > 0"));
            }
        }
        if self.jacket_index < 1.0 {
            return bad(format!("jacket_index = {} is below 1", self.jacket_index));
        }
        if self.cladding_index.is_nan() || self.cladding_index <= self.jacket_index {
            return bad(format!(
                "cladding_index {} must exceed jacket_index {}: the multimode region would guide nothing",
                self.cladding_index, self.jacket_index
            ));
        }
        if self.core_index.is_nan() || self.core_index <= self.cladding_index {
            return bad(format!(
                "core_index {} must exceed cladding_index {}: the cores would guide nothing",
                self.core_index, self.cladding_index
            ));
        }
        if self.cores.is_empty() {
            return bad("no cores: a lantern needs at least one port".into());
        }
        for (i, c) in self.cores.iter().enumerate() {
            if !(c.radius_um.is_finite() && c.radius_um > 0.0 && c.x_um.is_finite() && c.y_um.is_finite()) {
                return bad(format!("core {i} has a non-finite position or a radius <= 0"));
            }
            if c.x_um.hypot(c.y_um) + c.radius_um > self.cladding_radius_um {
                return bad(format!(
                    "core {i} at ({}, {}) um of radius {} um reaches outside the cladding of radius {} um",
                    c.x_um, c.y_um, c.radius_um, self.cladding_radius_um
                ));
            }
            for (j, d) in self.cores.iter().enumerate().take(i) {
                let gap = (c.x_um - d.x_um).hypot(c.y_um - d.y_um) - c.radius_um - d.radius_um;
                if gap < 0.0 {
                    return bad(format!("cores {j} and {i} overlap (by {:.3} um)", -gap));
                }
            }
        }
        Ok(self)
    }

    /// Number of ports.
    pub fn ports(&self) -> usize {
        self.cores.len()
    }

    /// Transverse scale at `z_um` from the entrance.
    pub fn scale_at(&self, z_um: f64) -> f64 {
        let t = (z_um / self.length_um).clamp(0.0, 1.0);
        match self.taper {
            TaperProfile::Linear => 1.0 + (self.taper_factor - 1.0) * t,
            TaperProfile::Exponential => self.taper_factor.powf(t),
        }
    }

    /// `n^2` on `grid` (micrometres) at `z_um`, each circle anti-aliased by the exact area of every
    /// pixel inside it: `n^2 = n_j^2 + f_clad (n_cl^2 - n_j^2) + sum f_core (n_co^2 - n_cl^2)`.
    pub fn index_squared(&self, grid: &Grid, z_um: f64, out: &mut [f64]) {
        let s = self.scale_at(z_um);
        out.fill(self.jacket_index.powi(2));
        add_disk(
            grid,
            0.0,
            0.0,
            self.cladding_radius_um * s,
            self.cladding_index.powi(2) - self.jacket_index.powi(2),
            out,
        );
        let contrast = self.core_index.powi(2) - self.cladding_index.powi(2);
        for c in &self.cores {
            add_core(grid, c.x_um * s, c.y_um * s, c.radius_um * s, contrast, out);
        }
    }
}

/// Adds `value * (area of the pixel inside the disk) / (pixel area)` to every pixel.
fn add_disk(grid: &Grid, cx: f64, cy: f64, r: f64, value: f64, out: &mut [f64]) {
    let h = 0.5 * grid.delta;
    let area = grid.weight();
    let to_index = |c: f64, c0: f64, n: usize| -> usize { (((c - c0) / grid.delta).floor().max(0.0) as usize).min(n) };
    let (iy0, iy1) = (
        to_index(cy - r - h, grid.y0 - h, grid.ny),
        to_index(cy + r + h, grid.y0 - h, grid.ny),
    );
    for iy in iy0..(iy1 + 1).min(grid.ny) {
        let (ya, yb) = (grid.y(iy) - h - cy, grid.y(iy) + h - cy);
        // Pixels of this row whose whole height lies in the disk, and those that touch it.
        let near = ya.abs().min(yb.abs()) * f64::from(u8::from(ya * yb > 0.0));
        let far = ya.abs().max(yb.abs());
        if near >= r {
            continue;
        }
        let outer = (r * r - near * near).sqrt();
        let inner = if far < r { (r * r - far * far).sqrt() } else { -1.0 };
        let (ix0, ix1) = (
            to_index(cx - outer - h, grid.x0 - h, grid.nx),
            to_index(cx + outer + h, grid.x0 - h, grid.nx),
        );
        for ix in ix0..(ix1 + 1).min(grid.nx) {
            let (xa, xb) = (grid.x(ix) - h - cx, grid.x(ix) + h - cx);
            let fraction = if xa >= -inner && xb <= inner {
                1.0
            } else {
                square_disk_overlap(xa, xb, ya, yb, r) / area
            };
            out[iy * grid.nx + ix] += value * fraction;
        }
    }
}

/// Adds a core: by the area of each pixel inside it ([`add_disk`]) when its radius is two pixels
/// or more, by the tent weights ([`add_disk_tent`]) when one pixel or less, and by a smooth blend
/// of both between. The area is exact either way; the tent keeps the centroid of a core smaller
/// than a pixel (the pixel areas would pull it to the pixel's centre: an error of first order in
/// the pitch, which the taper sweeps across every core), the areas smooth a resolved core less
/// (the tent's extra spread of a pixel moves the paper's single-mode core's LP01 index by 1.3e-4
/// on the 1 um grid, the areas by 4e-5).
fn add_core(grid: &Grid, cx: f64, cy: f64, r: f64, value: f64, out: &mut [f64]) {
    let t = (r / grid.delta - 1.0).clamp(0.0, 1.0);
    let areas = t * t * (3.0 - 2.0 * t);
    if areas > 0.0 {
        add_disk(grid, cx, cy, r, value * areas, out);
    }
    if areas < 1.0 {
        add_disk_tent(grid, cx, cy, r, value * (1.0 - areas), out);
    }
}

/// Adds `value` times the disk spread onto the pixels with the tent (bilinear) weights,
/// `(1 / dx^2) int_disk T(x - x_p) T(y - y_p)`, `T(t) = max(0, 1 - |t| / dx)`: the pixels hold
/// exactly the disk's area and its centroid, wherever it lies (a disk smaller than a pixel is not
/// moved to the pixel's centre, as by the area of each pixel inside it, [`add_disk`]), so a core
/// that the taper shrinks below the grid's pitch keeps its place and its strength: second order in
/// the pitch.
fn add_disk_tent(grid: &Grid, cx: f64, cy: f64, r: f64, value: f64, out: &mut [f64]) {
    let d = grid.delta;
    let to_index = |c: f64, c0: f64, n: usize| -> usize { (((c - c0) / d).floor().max(0.0) as usize).min(n - 1) };
    let (ix0, ix1) = (
        to_index(cx - r - d, grid.x0, grid.nx),
        to_index(cx + r + d, grid.x0, grid.nx) + 1,
    );
    let (iy0, iy1) = (
        to_index(cy - r - d, grid.y0, grid.ny),
        to_index(cy + r + d, grid.y0, grid.ny) + 1,
    );
    for iy in iy0..=iy1.min(grid.ny - 1) {
        let py = grid.y(iy) - cy;
        for ix in ix0..=ix1.min(grid.nx - 1) {
            let px = grid.x(ix) - cx;
            let mut weight = 0.0;
            // Four quadrants of the tent's support, each weighted (1 - |x - px|/d)(1 - |y - py|/d).
            for sx in [-1.0, 1.0] {
                for sy in [-1.0, 1.0] {
                    let (xa, xb) = if sx > 0.0 { (px, px + d) } else { (px - d, px) };
                    let (ya, yb) = if sy > 0.0 { (py, py + d) } else { (py - d, py) };
                    let [area, mx, my, mxy] = square_disk_moments(xa, xb, ya, yb, r);
                    // (1 - sx (x - px)/d) = (1 + sx px/d) - (sx/d) x, likewise in y.
                    let (ax, bx) = (1.0 + sx * px / d, -sx / d);
                    let (ay, by) = (1.0 + sy * py / d, -sy / d);
                    weight += ax * ay * area + ax * by * my + bx * ay * mx + bx * by * mxy;
                }
            }
            out[iy * grid.nx + ix] += value * weight / (d * d);
        }
    }
}

/// Exact area of `[xa, xb] x [ya, yb]` inside the disk of radius `r` at the origin: the integral
/// over x of the clipped chord, piecewise analytic between the points where the chord's ends cross
/// the rectangle's edges (`int sqrt(r^2 - x^2) dx = (x sqrt(r^2 - x^2) + r^2 asin(x / r)) / 2`).
pub fn square_disk_overlap(xa: f64, xb: f64, ya: f64, yb: f64, r: f64) -> f64 {
    square_disk_moments(xa, xb, ya, yb, r)[0]
}

/// The moments `[int 1, int x, int y, int x y]` of `[xa, xb] x [ya, yb]` inside the disk of
/// radius `r` at the origin: over x, the clipped chord `[lo, hi]` integrated in y
/// (`hi - lo`, `(hi^2 - lo^2) / 2`), piecewise analytic between the points where the chord's ends
/// cross the rectangle's edges, with `h = sqrt(r^2 - x^2)`: `int h = (x h + r^2 asin(x / r)) / 2`,
/// `int x h = -h^3 / 3`, `int h^2 = r^2 x - x^3 / 3`, `int x h^2 = r^2 x^2 / 2 - x^4 / 4`.
pub fn square_disk_moments(xa: f64, xb: f64, ya: f64, yb: f64, r: f64) -> [f64; 4] {
    let half_chord = |x: f64| (r * r - x * x).max(0.0).sqrt();
    let clamp = |x: f64| x.clamp(-r, r);
    // Primitives of h, x h, h^2, x h^2 (x clamped to the disk).
    let p_h = |x: f64| {
        let x = clamp(x);
        0.5 * (x * half_chord(x) + r * r * (x / r).asin())
    };
    let p_xh = |x: f64| -half_chord(clamp(x)).powi(3) / 3.0;
    let p_h2 = |x: f64| {
        let x = clamp(x);
        r * r * x - x * x * x / 3.0
    };
    let p_xh2 = |x: f64| {
        let x = clamp(x);
        0.5 * r * r * x * x - 0.25 * x * x * x * x
    };
    let (hy_a, hy_b) = (half_chord(ya), half_chord(yb));
    let mut cuts = [xa, xb, hy_a, -hy_a, hy_b, -hy_b, r, -r];
    for c in &mut cuts {
        *c = c.clamp(xa, xb);
    }
    cuts.sort_unstable_by(f64::total_cmp);
    let mut total = [0.0; 4];
    for w in cuts.windows(2) {
        let (a, b) = (w[0], w[1]);
        if b <= a {
            continue;
        }
        let mid = 0.5 * (a + b);
        let h = half_chord(mid);
        if h == 0.0 {
            continue;
        }
        // Upper end: the chord (+h) or the edge yb; lower end: -h or ya.
        let upper_is_chord = h < yb;
        let lower_is_chord = -h > ya;
        let top_mid = if upper_is_chord { h } else { yb };
        let bottom_mid = if lower_is_chord { -h } else { ya };
        if top_mid <= bottom_mid {
            continue;
        }
        let (dx1, dx2) = (b - a, 0.5 * (b * b - a * a));
        // int over [a, b] of (1, x) times (end, end^2 / 2) for each end.
        let end = |chord: bool, sign: f64, edge: f64| -> [f64; 4] {
            if chord {
                [
                    sign * (p_h(b) - p_h(a)),
                    sign * (p_xh(b) - p_xh(a)),
                    0.5 * (p_h2(b) - p_h2(a)),
                    0.5 * (p_xh2(b) - p_xh2(a)),
                ]
            } else {
                [edge * dx1, edge * dx2, 0.5 * edge * edge * dx1, 0.5 * edge * edge * dx2]
            }
        };
        let top = end(upper_is_chord, 1.0, yb);
        let bottom = end(lower_is_chord, -1.0, ya);
        // [hi - lo, x (hi - lo), (hi^2 - lo^2) / 2, x (hi^2 - lo^2) / 2].
        total[0] += top[0] - bottom[0];
        total[1] += top[1] - bottom[1];
        total[2] += top[2] - bottom[2];
        total[3] += top[3] - bottom[3];
    }
    total
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The last digits a file's rounding leaves make no other lantern; a core moved by a
    /// nanometre, a longer taper or another profile do.
    #[test]
    fn the_same_lantern_to_rounding_and_no_further() {
        let paper = LanternGeometry::from_toml(include_str!("../../examples/paper-19port.toml"), "paper").unwrap();
        let mut rounded = paper.clone();
        rounded.core_index += 2e-16;
        rounded.cores[3].y_um *= 1.0 + 1e-13;
        rounded.cores[0].x_um = -0.0;
        assert!(paper.same_lantern(&rounded, 1e-9) && rounded != paper);
        let mut moved = paper.clone();
        moved.cores[5].x_um += 1e-3;
        assert!(!paper.same_lantern(&moved, 1e-9));
        let mut longer = paper.clone();
        longer.length_um *= 1.0 + 1e-6;
        assert!(!paper.same_lantern(&longer, 1e-9));
        let mut fewer = paper.clone();
        fewer.cores.pop();
        assert!(!paper.same_lantern(&fewer, 1e-9));
    }

    #[test]
    fn square_disk_overlap_matches_known_areas() {
        let pi = std::f64::consts::PI;
        // Whole disk, quarter disk, a square inside, a square outside.
        assert!((square_disk_overlap(-2.0, 2.0, -2.0, 2.0, 1.0) - pi).abs() < 1e-14);
        assert!((square_disk_overlap(0.0, 1.0, 0.0, 1.0, 1.0) - pi / 4.0).abs() < 1e-14);
        assert!((square_disk_overlap(-0.3, 0.2, 0.1, 0.5, 1.0) - 0.2).abs() < 1e-14);
        assert_eq!(square_disk_overlap(1.0, 2.0, 1.0, 2.0, 1.0), 0.0);
        // Half plane cut: the strip x in [0.5, 2] of the unit disk: a circular segment.
        let segment = (pi / 3.0) - 0.5 * 3f64.sqrt() / 2.0;
        assert!((square_disk_overlap(0.5, 2.0, -2.0, 2.0, 1.0) - segment).abs() < 1e-14);
    }

    /// The moments of a rectangle inside a disk against a fine midpoint sum, and the tent-spread
    /// disk's area and centroid exactly, for a disk smaller than a pixel off the pixel centres.
    #[test]
    fn disk_moments_and_the_tent_spread_disk() {
        let (xa, xb, ya, yb, r) = (-0.3, 0.9, -0.8, 0.45, 1.0);
        let m = square_disk_moments(xa, xb, ya, yb, r);
        let k = 2000;
        let mut sum = [0.0; 4];
        for i in 0..k {
            for j in 0..k {
                let x = xa + (i as f64 + 0.5) * (xb - xa) / k as f64;
                let y = ya + (j as f64 + 0.5) * (yb - ya) / k as f64;
                if x * x + y * y < r * r {
                    let w = (xb - xa) * (yb - ya) / (k * k) as f64;
                    for (s, v) in sum.iter_mut().zip([1.0, x, y, x * y]) {
                        *s += w * v;
                    }
                }
            }
        }
        for (a, b) in m.iter().zip(sum) {
            assert!((a - b).abs() < 2e-5, "moments {m:?} against {sum:?}");
        }
        let grid = Grid::cell_centred(16, 16.0);
        for (cx, cy, r) in [(0.31, -0.27, 0.2), (2.9, 1.45, 0.7), (-3.3, 2.1, 2.6)] {
            let mut out = vec![0.0; grid.len()];
            add_disk_tent(&grid, cx, cy, r, 1.0, &mut out);
            let (mut area, mut x, mut y) = (0.0, 0.0, 0.0);
            for (p, v) in out.iter().enumerate() {
                let (px, py) = (grid.x(p % 16), grid.y(p / 16));
                area += v;
                x += v * px;
                y += v * py;
            }
            let exact = std::f64::consts::PI * r * r;
            assert!((area - exact).abs() < 1e-12, "area {area} against {exact}");
            assert!(
                (x / area - cx).abs() < 1e-12 && (y / area - cy).abs() < 1e-12,
                "centroid ({}, {})",
                x / area,
                y / area
            );
        }
    }

    #[test]
    fn anti_aliased_disk_has_the_exact_area() {
        let grid = Grid::cell_centred(64, 64.0);
        let mut out = vec![0.0; grid.len()];
        add_disk(&grid, 3.3, -7.1, 11.7, 1.0, &mut out);
        let area: f64 = out.iter().sum::<f64>() * grid.weight();
        assert!((area - std::f64::consts::PI * 11.7 * 11.7).abs() < 1e-9, "{area}");
        assert!(out.iter().all(|&f| (-1e-15..=1.0 + 1e-15).contains(&f)));
    }

    #[test]
    fn the_paper_geometry_loads_and_bad_ones_are_refused() {
        let text =
            std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../examples/paper-19port.toml")).unwrap();
        let g = LanternGeometry::from_toml(&text, "paper-19port.toml").unwrap();
        assert_eq!(g.ports(), 19);
        assert!((g.scale_at(g.length_um) - 8.0).abs() < 1e-12);
        assert!((g.cores[0].radius_um * 8.0 - 2.2).abs() < 1e-12);
        let mut overlapping = g.clone();
        overlapping.cores[1].x_um = overlapping.cores[0].x_um + 0.1;
        overlapping.cores[1].y_um = overlapping.cores[0].y_um;
        assert!(overlapping.validated("x").unwrap_err().to_string().contains("overlap"));
        let mut outside = g.clone();
        outside.cores[3].x_um = 18.4;
        outside.cores[3].y_um = 0.0;
        assert!(
            outside
                .validated("x")
                .unwrap_err()
                .to_string()
                .contains("outside the cladding")
        );
        let mut unguided = g.clone();
        unguided.core_index = unguided.cladding_index;
        assert!(
            unguided
                .validated("x")
                .unwrap_err()
                .to_string()
                .contains("guide nothing")
        );
        assert!(LanternGeometry::from_toml("wavelength_um = 1.55", "y").is_err());
    }
}
