//! Scalar paraxial finite-difference beam propagation (FD-BPM) for z-varying index profiles.
//!
//! The envelope `psi` of `E = psi exp(i k0 n0 z)` obeys `d psi / dz = (A_x + A_y) psi` with
//! `A_x = i / (2 k0 n0) [d2/dx2 + V / 2]`, `A_y` likewise in y, `V = k0^2 (n^2 - n0^2)`. A step of
//! `dz` is Crank-Nicolson with the Peaceman-Rachford ADI split (Hadley 1992), `n^2` at the step's
//! midpoint: `(1 - X) psi* = (1 + Y) psi`, `(1 - Y) psi' = (1 + X) psi*` with `X = dz/2 A_x`,
//! `Y = dz/2 A_y`, tridiagonal solves along x, then along y. Its splitting error is proportional
//! to the change of `psi` over the step, so fields close to modes at the reference index are
//! carried almost exactly at large steps. Each half is a Cayley transform of a skew-Hermitian
//! operator, so without absorbing layers the scheme keeps `|(1 + Y) psi|` exactly and power
//! cannot grow without bound; the power itself is conserved only to O(dz^2) (see BENCHMARKS.md
//! for the measured budget). Perfectly matched layers are complex coordinate stretches
//! `s = 1 + i sigma (depth / width)^2` over the outer cells of each side.
//!
//! Fields are stored as separate real and imaginary planes, row-major `[y][x]`; the x half runs on
//! panels of rows transposed into the cache, so every sweep is a vector operation over whole rows.

use num_complex::Complex64 as C64;

use crate::error::{ModelError, Result, require_positive};
use crate::grid::Grid;
use crate::transpose::transpose_block;

/// Grid and step of a BPM run. Lengths in micrometres.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct BpmSettings {
    pub dx_um: f64,
    pub dz_um: f64,
    pub width_um: f64,
    /// Absorbing cells on each side (inside the width).
    pub pml_cells: usize,
    /// Peak of the PML stretch `sigma` (dimensionless).
    pub pml_strength: f64,
}

impl Default for BpmSettings {
    /// The paper's grid: 1 um, dz = 50 um, 512 um wide, 8 PML cells a side.
    fn default() -> Self {
        Self {
            dx_um: 1.0,
            dz_um: 50.0,
            width_um: 512.0,
            pml_cells: 8,
            pml_strength: 1.2,
        }
    }
}

impl BpmSettings {
    /// The cell-centred square grid of this run.
    pub fn grid(&self) -> Result<Grid> {
        require_positive("dx_um", self.dx_um)?;
        require_positive("dz_um", self.dz_um)?;
        require_positive("width_um", self.width_um)?;
        let n = (self.width_um / self.dx_um).round() as usize;
        if n < 2 * self.pml_cells + 8 {
            return Err(ModelError::Parameter {
                name: "width_um",
                value: self.width_um,
                expected: format!("at least {} pixels of {} um beyond the PML", 8, self.dx_um),
            });
        }
        Ok(Grid::cell_centred(n, n as f64 * self.dx_um))
    }
}

/// The PML-stretched second difference along one axis,
/// `D psi_i = l_i psi_{i-1} + d_i psi_i + u_i psi_{i+1}`.
#[derive(Debug, Clone)]
struct Axis {
    lower: Vec<C64>,
    diag: Vec<C64>,
    upper: Vec<C64>,
}

impl Axis {
    fn new(n: usize, dx: f64, pml_cells: usize, strength: f64) -> Self {
        // Stretch at integer (i) and half-integer (i + 1/2) positions, depth measured in cells from
        // the inner edge of the layer.
        let stretch = |pos: f64| -> C64 {
            let lo = pml_cells as f64 - 0.5;
            let hi = n as f64 - 0.5 - pml_cells as f64;
            let depth = if pos < lo {
                lo - pos
            } else if pos > hi {
                pos - hi
            } else {
                0.0
            };
            let t = depth / pml_cells.max(1) as f64;
            C64::new(1.0, strength * t * t)
        };
        let mut lower = vec![C64::default(); n];
        let mut diag = vec![C64::default(); n];
        let mut upper = vec![C64::default(); n];
        for i in 0..n {
            let s = stretch(i as f64);
            let l = 1.0 / (s * stretch(i as f64 - 0.5) * dx * dx);
            let u = 1.0 / (s * stretch(i as f64 + 0.5) * dx * dx);
            lower[i] = if i > 0 { l } else { C64::default() };
            upper[i] = if i + 1 < n { u } else { C64::default() };
            diag[i] = -(l + u);
        }
        Self { lower, diag, upper }
    }
}

/// A field as real and imaginary planes on an `n x n` grid.
#[derive(Debug, Clone, PartialEq)]
pub struct Field {
    pub n: usize,
    pub re: Vec<f64>,
    pub im: Vec<f64>,
}

impl Field {
    /// From complex samples, row-major.
    pub fn from_complex(n: usize, values: &[C64]) -> Self {
        Self {
            n,
            re: values.iter().map(|z| z.re).collect(),
            im: values.iter().map(|z| z.im).collect(),
        }
    }

    /// Complex samples, row-major.
    pub fn to_complex(&self) -> Vec<C64> {
        self.re.iter().zip(&self.im).map(|(&r, &i)| C64::new(r, i)).collect()
    }

    /// `sum |psi|^2` (multiply by the pixel area for power).
    pub fn norm_sqr(&self) -> f64 {
        self.re.iter().map(|v| v * v).sum::<f64>() + self.im.iter().map(|v| v * v).sum::<f64>()
    }

    fn zeros(n: usize) -> Self {
        Self {
            n,
            re: vec![0.0; n * n],
            im: vec![0.0; n * n],
        }
    }
}

/// Rows of the field that one panel of the x half carries, transposed, through the cache.
const PANEL_ROWS: usize = 16;

/// Columns that one strip of a tridiagonal solve carries from its forward to its backward sweep.
const STRIP: usize = 64;

/// Real and imaginary planes seen as `rows x width` blocks whose rows are `stride` apart.
struct Planes<'a> {
    re: &'a [f64],
    im: &'a [f64],
    stride: usize,
    width: usize,
}

/// As [`Planes`], writable.
struct PlanesMut<'a> {
    re: &'a mut [f64],
    im: &'a mut [f64],
    stride: usize,
    width: usize,
}

impl Field {
    fn planes(&self) -> Planes<'_> {
        Planes {
            re: &self.re,
            im: &self.im,
            stride: self.n,
            width: self.n,
        }
    }

    fn planes_mut(&mut self) -> PlanesMut<'_> {
        PlanesMut {
            re: &mut self.re,
            im: &mut self.im,
            stride: self.n,
            width: self.n,
        }
    }
}

/// The x half's panel: `PANEL_ROWS` rows of `(1 + Y) psi` transposed (`[x][y]`), the `V / 2`
/// they see, and the explicit x product (first the panel's rows of `(1 + Y) psi` untransposed).
#[derive(Debug, Clone)]
struct Panel {
    re: Vec<f64>,
    im: Vec<f64>,
    half_v: Vec<f64>,
    out_re: Vec<f64>,
    out_im: Vec<f64>,
}

/// One BPM run's fixed operators and scratch planes.
#[derive(Debug, Clone)]
pub struct Propagator {
    grid: Grid,
    k0: f64,
    n0: f64,
    dz: f64,
    axis: Axis,
    /// The right side of the y half, then its solution, swapped into the field.
    rhs: Field,
    panel: Panel,
    /// Thomas factors `c'` of one strip of a solve, `[n][STRIP]`.
    factors_re: Vec<f64>,
    factors_im: Vec<f64>,
    /// `V / 2`.
    half_v: Vec<f64>,
}

impl Propagator {
    /// A propagator at `wavelength_um` with reference index `n0`.
    pub fn new(settings: &BpmSettings, wavelength_um: f64, n0: f64) -> Result<Self> {
        require_positive("wavelength_um", wavelength_um)?;
        require_positive("reference index", n0)?;
        require_positive("pml_strength", settings.pml_strength + f64::MIN_POSITIVE)?;
        let grid = settings.grid()?;
        let k0 = 2.0 * std::f64::consts::PI / wavelength_um;
        let n = grid.nx;
        let panel_plane = || vec![0.0; n * PANEL_ROWS];
        Ok(Self {
            axis: Axis::new(n, settings.dx_um, settings.pml_cells, settings.pml_strength),
            grid,
            k0,
            n0,
            dz: settings.dz_um,
            rhs: Field::zeros(n),
            panel: Panel {
                re: panel_plane(),
                im: panel_plane(),
                half_v: panel_plane(),
                out_re: panel_plane(),
                out_im: panel_plane(),
            },
            factors_re: vec![0.0; n * STRIP],
            factors_im: vec![0.0; n * STRIP],
            half_v: vec![0.0; n * n],
        })
    }

    /// The grid (micrometres).
    pub fn grid(&self) -> &Grid {
        &self.grid
    }

    /// Step size (um).
    pub fn dz_um(&self) -> f64 {
        self.dz
    }

    /// Advances `field` by one step through the index profile `index_squared` (`n^2` at the
    /// step's midpoint).
    ///
    /// The x half runs on panels of `PANEL_ROWS` rows transposed into the cache, where x runs
    /// across rows: the product `(1 + Y) psi` of the panel's rows, the solve of
    /// `(1 - X) psi* = (1 + Y) psi` and the product `(1 + X) psi*` happen there, and only the
    /// last goes back to a plane, the right side of the y half's solve.
    pub fn step(&mut self, field: &mut Field, index_squared: &[f64]) {
        self.set_index(index_squared);
        let a = self.a();
        let n = field.n;
        let panel = &mut self.panel;
        for y0 in (0..n).step_by(PANEL_ROWS) {
            let width = PANEL_ROWS.min(n - y0);
            // (1 + Y) psi on the panel's rows, transposed into the panel.
            let rows = PlanesMut {
                re: &mut panel.out_re,
                im: &mut panel.out_im,
                stride: n,
                width: n,
            };
            stencil_rows(&self.axis, a, (&self.half_v, n), field.planes(), rows, y0..y0 + width);
            let (src, dst) = (
                (&panel.out_re[..], &panel.out_im[..]),
                (&mut panel.re[..], &mut panel.im[..]),
            );
            transpose_planes(src, n, dst, PANEL_ROWS, width, n);
            transpose_block(&self.half_v[y0 * n..], n, &mut panel.half_v, PANEL_ROWS, width, n);
            // (1 - X) psi* = (1 + Y) psi, then (1 + X) psi* into the right side of the y half.
            let v = (&panel.half_v[..], PANEL_ROWS);
            let mut psi = PlanesMut {
                re: &mut panel.re,
                im: &mut panel.im,
                stride: PANEL_ROWS,
                width,
            };
            implicit_rows(&self.axis, a, v, &mut psi, (&mut self.factors_re, &mut self.factors_im));
            let out = PlanesMut {
                re: &mut panel.out_re,
                im: &mut panel.out_im,
                stride: PANEL_ROWS,
                width,
            };
            stencil_rows(&self.axis, a, v, psi.frozen(), out, 0..n);
            let (src, dst) = (
                (&panel.out_re[..], &panel.out_im[..]),
                (&mut self.rhs.re[y0 * n..], &mut self.rhs.im[y0 * n..]),
            );
            transpose_planes(src, PANEL_ROWS, dst, n, n, width);
        }
        // (1 - Y) psi' = (1 + X) psi*.
        implicit_rows(
            &self.axis,
            a,
            (&self.half_v, n),
            &mut self.rhs.planes_mut(),
            (&mut self.factors_re, &mut self.factors_im),
        );
        std::mem::swap(&mut field.re, &mut self.rhs.re);
        std::mem::swap(&mut field.im, &mut self.rhs.im);
    }

    /// What a lossless step keeps exactly: `sum |(1 + Y) psi|^2 dx^2`, `Y` of the last step's index
    /// profile.
    pub fn invariant(&mut self, field: &Field) -> f64 {
        let a = self.a();
        let n = field.n;
        stencil_rows(
            &self.axis,
            a,
            (&self.half_v, n),
            field.planes(),
            self.rhs.planes_mut(),
            0..n,
        );
        self.rhs.norm_sqr() * self.grid.weight()
    }

    /// Power of the field on the grid, `sum |psi|^2 dx^2`.
    pub fn power(&self, field: &Field) -> f64 {
        field.norm_sqr() * self.grid.weight()
    }

    /// `a = i dz / (4 k0 n0)`: half a step of the operator's factor `i / (2 k0 n0)`.
    fn a(&self) -> C64 {
        C64::new(0.0, self.dz / (4.0 * self.k0 * self.n0))
    }

    fn set_index(&mut self, index_squared: &[f64]) {
        let (k2, n0_sq) = (self.k0 * self.k0, self.n0 * self.n0);
        for (v, &n2) in self.half_v.iter_mut().zip(index_squared) {
            *v = 0.5 * k2 * (n2 - n0_sq);
        }
    }
}

/// [`transpose_block`] of a real and an imaginary plane alike.
fn transpose_planes(
    (src_re, src_im): (&[f64], &[f64]),
    src_stride: usize,
    (dst_re, dst_im): (&mut [f64], &mut [f64]),
    dst_stride: usize,
    rows: usize,
    cols: usize,
) {
    transpose_block(src_re, src_stride, dst_re, dst_stride, rows, cols);
    transpose_block(src_im, src_stride, dst_im, dst_stride, rows, cols);
}

impl<'a> PlanesMut<'a> {
    fn frozen(&self) -> Planes<'_> {
        Planes {
            re: self.re,
            im: self.im,
            stride: self.stride,
            width: self.width,
        }
    }
}

/// Rows `rows` of `input + a (D + V/2) input` into the rows of `out` from 0, `D` acting across
/// rows (row `i` mixes rows `i - 1`, `i`, `i + 1`), `V/2` per pixel (`half_v` with its row
/// stride), `a` purely imaginary.
fn stencil_rows(
    axis: &Axis,
    a: C64,
    (half_v, v_stride): (&[f64], usize),
    input: Planes,
    out: PlanesMut,
    rows: std::ops::Range<usize>,
) {
    let n = axis.diag.len();
    let w = input.width;
    for (o, i) in rows.enumerate() {
        let (l, u) = (a * axis.lower[i], a * axis.upper[i]);
        let d = C64::new(1.0, 0.0) + a * axis.diag[i];
        let v = &half_v[i * v_stride..][..w];
        let (out_re, out_im) = (&mut out.re[o * out.stride..][..w], &mut out.im[o * out.stride..][..w]);
        let at = |j: usize| (&input.re[j * input.stride..][..w], &input.im[j * input.stride..][..w]);
        let (re, im) = at(i);
        for x in 0..w {
            let (cr, ci) = (d.re, d.im + a.im * v[x]);
            out_re[x] = cr * re[x] - ci * im[x];
            out_im[x] = cr * im[x] + ci * re[x];
        }
        let neighbours = [(i.checked_sub(1), l), ((i + 1 < n).then_some(i + 1), u)];
        for (j, c) in neighbours {
            let Some(j) = j else { continue };
            let (nre, nim) = at(j);
            for x in 0..w {
                out_re[x] += c.re * nre[x] - c.im * nim[x];
                out_im[x] += c.re * nim[x] + c.im * nre[x];
            }
        }
    }
}

/// Solves `(1 - a (D + V/2)) psi = field` in place, `D` across rows, by the Thomas algorithm
/// run for all columns at once: pivot `p_i = 1 - a (d_i + v_i) + a l_i c'_{i-1}`,
/// `c'_i = -a u_i / p_i`, `g_i = (r_i + a l_i g_{i-1}) / p_i`, then `psi_i = g_i - c'_i psi_{i+1}`.
/// Column strips narrow enough that a strip's field and factors stay in cache between the
/// forward and the backward sweep; `factors` holds one strip's `c'`, `[n][STRIP]`.
fn implicit_rows(
    axis: &Axis,
    a: C64,
    (half_v, v_stride): (&[f64], usize),
    field: &mut PlanesMut,
    (factors_re, factors_im): (&mut [f64], &mut [f64]),
) {
    let n = axis.diag.len();
    let stride = field.stride;
    for first in (0..field.width).step_by(STRIP) {
        let width = STRIP.min(field.width - first);
        for i in 0..n {
            let (l, u) = (a * axis.lower[i], -a * axis.upper[i]);
            let d = C64::new(1.0, 0.0) - a * axis.diag[i];
            let start = i * stride + first;
            let v = &half_v[i * v_stride + first..][..width];
            let (prev_c, cur_c) = factors_re.split_at_mut(i * STRIP);
            let (prev_ci, cur_ci) = factors_im.split_at_mut(i * STRIP);
            let (cr, ci) = (&mut cur_c[..width], &mut cur_ci[..width]);
            let (prev, cur) = field.re.split_at_mut(start);
            let (prev_im, cur_im) = field.im.split_at_mut(start);
            let (re, im) = (&mut cur[..width], &mut cur_im[..width]);
            // pivot = d - a v + l c'_{i-1}; right side r + l g_{i-1} (no previous row at i = 0).
            if i == 0 {
                for x in 0..width {
                    let (pr, pi) = (d.re, d.im - a.im * v[x]);
                    let scale = 1.0 / (pr * pr + pi * pi);
                    let (inv_r, inv_i) = (pr * scale, -pi * scale);
                    cr[x] = u.re * inv_r - u.im * inv_i;
                    ci[x] = u.re * inv_i + u.im * inv_r;
                    let (r, m) = (re[x], im[x]);
                    re[x] = r * inv_r - m * inv_i;
                    im[x] = r * inv_i + m * inv_r;
                }
                continue;
            }
            let (qr, qi) = (
                &prev_c[(i - 1) * STRIP..][..width],
                &prev_ci[(i - 1) * STRIP..][..width],
            );
            let (gr, gi) = (&prev[start - stride..][..width], &prev_im[start - stride..][..width]);
            for x in 0..width {
                let pr = d.re + l.re * qr[x] - l.im * qi[x];
                let pi = d.im - a.im * v[x] + l.re * qi[x] + l.im * qr[x];
                let r = re[x] + l.re * gr[x] - l.im * gi[x];
                let m = im[x] + l.re * gi[x] + l.im * gr[x];
                let scale = 1.0 / (pr * pr + pi * pi);
                let (inv_r, inv_i) = (pr * scale, -pi * scale);
                cr[x] = u.re * inv_r - u.im * inv_i;
                ci[x] = u.re * inv_i + u.im * inv_r;
                re[x] = r * inv_r - m * inv_i;
                im[x] = r * inv_i + m * inv_r;
            }
        }
        for i in (0..n.saturating_sub(1)).rev() {
            let start = i * stride + first;
            let (cur, next) = field.re.split_at_mut(start + stride);
            let (cur_im, next_im) = field.im.split_at_mut(start + stride);
            let (re, im) = (&mut cur[start..start + width], &mut cur_im[start..start + width]);
            let (nre, nim) = (&next[..width], &next_im[..width]);
            let (cr, ci) = (&factors_re[i * STRIP..][..width], &factors_im[i * STRIP..][..width]);
            for x in 0..width {
                re[x] -= cr[x] * nre[x] - ci[x] * nim[x];
                im[x] -= cr[x] * nim[x] + ci[x] * nre[x];
            }
        }
    }
}
