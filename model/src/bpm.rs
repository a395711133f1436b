//! Scalar paraxial finite-difference beam propagation (FD-BPM) for z-varying index profiles.
//!
//! The envelope `psi` of `E = psi exp(i k0 n0 z)` obeys `d psi / dz = (A_x + A_y) psi` with
//! `A_x = i / (2 k0 n0) [d2/dx2 + V / 2]`, `A_y` likewise in y, `V = k0^2 (n^2 - n0^2)`. A step of
//! `dz` applies Crank-Nicolson (Cayley) factors `C_X = (1 + X) (1 - X)^-1`, `X = dz/2 A_x` (a
//! tridiagonal solve along x, then a tridiagonal product), and likewise `C_Y`, in a staggered
//! composition ([`Propagator::propagate`]): the x factors at the steps' midpoints, the y factors
//! at the boundaries between steps (half steps at the two ends). In the middle of a run this is
//! the Peaceman-Rachford step; read whole it is symmetric, so the scheme is second order with an
//! error even in `dz` (what Richardson extrapolation needs), and each factor is the Cayley
//! transform of a skew-Hermitian operator, so without absorbing layers a run is exactly unitary:
//! the power is conserved to rounding, never gained. A run read backwards is its own transpose,
//! so back-propagation through the reversed structure gives exactly the transpose of the forward
//! propagator (reciprocity to rounding). Perfectly matched layers are complex coordinate stretches
//! `s = 1 + i sigma (depth / width)^2` over the outer cells of each side.
//!
//! Fields are stored as separate real and imaginary planes, row-major `[y][x]`; the x factor runs
//! on panels of rows transposed into the cache, so every sweep is a vector operation over whole
//! rows, compiled for AVX-512 or AVX2 + FMA when the processor has them ([`multiversion!`]).

use num_complex::Complex64 as C64;

use crate::error::{ModelError, Result, require_positive};
use crate::grid::Grid;
use crate::simd::{madd, multiversion, sum_of_squares};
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
    /// Richardson extrapolation: a basis is extrapolated from a solve at dz and one at dz/2
    /// ([`crate::bpm_extrapolation`]), which cancels the scheme's second-order error (a lantern
    /// basis's use of it).
    #[serde(default = "yes")]
    pub richardson: bool,
    /// The transverse grid follows a taper: `dx_um` is its pitch at the large end, finer towards
    /// the small end (a lantern basis's use of it).
    #[serde(default = "yes")]
    pub grid_follows_taper: bool,
}

fn yes() -> bool {
    true
}

impl Default for BpmSettings {
    /// The paper's grid (1 um, 512 um wide, 8 PML cells a side) at dz = 25 um, extrapolated with a
    /// solve at 12.5 um: converged in the paper lantern's port intensities to 1e-3 (docs/validation.md).
    fn default() -> Self {
        Self {
            dx_um: 1.0,
            dz_um: 25.0,
            width_um: 512.0,
            pml_cells: 8,
            pml_strength: 1.2,
            richardson: true,
            grid_follows_taper: true,
        }
    }
}

impl BpmSettings {
    /// The paper's own run: one solve at dz = 50 um on its grid.
    pub fn paper() -> Self {
        Self {
            dz_um: 50.0,
            richardson: false,
            ..Self::default()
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
        sum_of_squares(&self.re) + sum_of_squares(&self.im)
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

/// The x factor's panel: `PANEL_ROWS` rows of the field transposed (`[x][y]`), the `n^2` they see,
/// and the explicit x product (first, when the y factor ends there, the panel's rows of
/// `(1 + Y) psi` untransposed).
#[derive(Debug, Clone)]
struct Panel {
    re: Vec<f64>,
    im: Vec<f64>,
    index_squared: Vec<f64>,
    out_re: Vec<f64>,
    out_im: Vec<f64>,
}

/// One BPM run's fixed operators and scratch planes.
#[derive(Debug, Clone)]
pub struct Propagator {
    grid: Grid,
    k0: f64,
    n0: f64,
    axis: Axis,
    /// The x factor's result, on which the y factor may run in place.
    rhs: Field,
    panel: Panel,
    /// Thomas factors `c'` of one strip of a solve, `[n][STRIP]`.
    factors_re: Vec<f64>,
    factors_im: Vec<f64>,
    /// `n^2` at the boundary between steps, at a step's midpoint and at the next one's.
    boundary_n2: Vec<f64>,
    midpoint_n2: Vec<f64>,
    next_n2: Vec<f64>,
}

/// What the operator of a factor is made with at its point of the run: the reference index and
/// the grid's pitch there (the transverse grid may follow a taper; the differences are taken in
/// pixels and scaled by `1 / pitch^2`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Reference {
    pub n0: f64,
    pub pitch_um: f64,
}

/// A point along a run where the index profile is needed, counted in the direction of travel:
/// the boundary before step `k` (`k = steps` the end) or the midpoint of step `k`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StepPoint {
    Boundary(usize),
    Midpoint(usize),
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
            axis: Axis::new(n, 1.0, settings.pml_cells, settings.pml_strength),
            grid,
            k0,
            n0,
            rhs: Field::zeros(n),
            panel: Panel {
                re: panel_plane(),
                im: panel_plane(),
                index_squared: panel_plane(),
                out_re: panel_plane(),
                out_im: panel_plane(),
            },
            factors_re: vec![0.0; n * STRIP],
            factors_im: vec![0.0; n * STRIP],
            boundary_n2: vec![0.0; n * n],
            midpoint_n2: vec![0.0; n * n],
            next_n2: vec![0.0; n * n],
        })
    }

    /// The grid (micrometres).
    pub fn grid(&self) -> &Grid {
        &self.grid
    }

    /// The reference index it was made with.
    pub fn n0(&self) -> f64 {
        self.n0
    }

    /// Propagates `field` over steps of the lengths `steps_um`, in the order of travel:
    /// `C_Y(b_n) C_X(m_n-1) C_Y(b_n-1) ... C_Y(b_1) C_X(m_0) C_Y(b_0)`, `C_X(m_k)` the Cayley factor
    /// of x over step k with `n^2` at its midpoint, `C_Y(b_k)` that of y over half of each step
    /// beside the boundary `b_k` with `n^2` there. `index_at` writes `n^2` at a point of the run and
    /// returns the reference index there; `after_step` sees the field after each step's x factor, a
    /// unitary image of the field.
    ///
    /// Each y factor's product `(1 + Y) chi` is made inside the next x factor's panels, transposed
    /// into the cache with the solve of `(1 - X) chi' = (1 + Y) chi` and the product `(1 + X) chi'`:
    /// a step costs two tridiagonal solves and two products, as a Peaceman-Rachford step.
    pub fn propagate(
        &mut self,
        field: &mut Field,
        steps_um: &[f64],
        index_at: &mut dyn FnMut(StepPoint, &mut [f64]) -> Reference,
        after_step: &mut dyn FnMut(&Field),
    ) {
        let n = self.grid.nx;
        assert_eq!(field.n, n, "BPM field: {} pixels across on a grid of {n}", field.n);
        let Some(&last) = steps_um.last() else {
            return;
        };
        let (mut boundary, mut midpoint, mut next) = (
            std::mem::take(&mut self.boundary_n2),
            std::mem::take(&mut self.midpoint_n2),
            std::mem::take(&mut self.next_n2),
        );
        let mut boundary_n0 = index_at(StepPoint::Boundary(0), &mut boundary);
        let mut midpoint_n0 = index_at(StepPoint::Midpoint(0), &mut midpoint);
        let mut y_dz = 0.5 * steps_um[0];
        self.y_solve(field, &boundary, y_dz, boundary_n0);
        for (k, &dz) in steps_um.iter().enumerate() {
            self.x_factor(field, (&boundary, y_dz, boundary_n0), (&midpoint, dz, midpoint_n0));
            std::mem::swap(&mut field.re, &mut self.rhs.re);
            std::mem::swap(&mut field.im, &mut self.rhs.im);
            after_step(field);
            if k + 1 < steps_um.len() {
                // An interior boundary: the mean of the two midpoints beside it.
                let next_n0 = index_at(StepPoint::Midpoint(k + 1), &mut next);
                for ((b, m), x) in boundary.iter_mut().zip(&midpoint).zip(&next) {
                    *b = 0.5 * (m + x);
                }
                boundary_n0 = Reference {
                    n0: 0.5 * (midpoint_n0.n0 + next_n0.n0),
                    pitch_um: 0.5 * (midpoint_n0.pitch_um + next_n0.pitch_um),
                };
                std::mem::swap(&mut midpoint, &mut next);
                midpoint_n0 = next_n0;
            } else {
                boundary_n0 = index_at(StepPoint::Boundary(k + 1), &mut boundary);
            }
            y_dz = 0.5 * (dz + steps_um.get(k + 1).copied().unwrap_or(0.0));
            self.y_solve(field, &boundary, y_dz, boundary_n0);
        }
        let end = HalfStep::new(&self.axis, 0.5 * last, self.k0, boundary_n0);
        stencil_rows(end, &boundary, n, field.planes(), self.rhs.planes_mut(), 0..n);
        std::mem::swap(&mut field.re, &mut self.rhs.re);
        std::mem::swap(&mut field.im, &mut self.rhs.im);
        (self.boundary_n2, self.midpoint_n2, self.next_n2) = (boundary, midpoint, next);
    }

    /// The solve `(1 - Y) chi = psi` of a y factor over `dz`, in place (its product is made in the
    /// next x factor's panels).
    fn y_solve(&mut self, field: &mut Field, index_squared: &[f64], dz: f64, reference: Reference) {
        let n = self.grid.nx;
        assert_eq!(index_squared.len(), n * n, "BPM index profile: {n} x {n} values");
        let op = HalfStep::new(&self.axis, dz, self.k0, reference);
        implicit_rows(
            op,
            index_squared,
            n,
            &mut field.planes_mut(),
            &mut self.factors_re,
            &mut self.factors_im,
        );
    }

    /// The x factor `(1 + X) (1 - X)^-1` through `index_squared` applied to `(1 + Y) field`, the
    /// end of a y factor over `y_weight` steps through `y_index_squared` whose solve is done, panel
    /// by panel, into `rhs`.
    fn x_factor(
        &mut self,
        field: &Field,
        (y_index_squared, y_dz, y_n0): (&[f64], f64, Reference),
        (index_squared, dz, n0): (&[f64], f64, Reference),
    ) {
        let n = self.grid.nx;
        assert_eq!(index_squared.len(), n * n, "BPM index profile: {n} x {n} values");
        let op = HalfStep::new(&self.axis, dz, self.k0, n0);
        let y_op = HalfStep::new(&self.axis, y_dz, self.k0, y_n0);
        let panel = &mut self.panel;
        for y0 in (0..n).step_by(PANEL_ROWS) {
            let width = PANEL_ROWS.min(n - y0);
            let dst = (&mut panel.re[..], &mut panel.im[..]);
            // (1 + Y) chi on the panel's rows, transposed into the panel.
            let rows = PlanesMut {
                re: &mut panel.out_re,
                im: &mut panel.out_im,
                stride: n,
                width: n,
            };
            stencil_rows(y_op, y_index_squared, n, field.planes(), rows, y0..y0 + width);
            transpose_planes((&panel.out_re[..], &panel.out_im[..]), n, dst, PANEL_ROWS, width, n);
            transpose_block(
                &index_squared[y0 * n..],
                n,
                &mut panel.index_squared,
                PANEL_ROWS,
                width,
                n,
            );
            // (1 - X) chi = psi, then (1 + X) chi into `rhs`.
            let n2 = &panel.index_squared[..];
            let mut psi = PlanesMut {
                re: &mut panel.re,
                im: &mut panel.im,
                stride: PANEL_ROWS,
                width,
            };
            implicit_rows(op, n2, PANEL_ROWS, &mut psi, &mut self.factors_re, &mut self.factors_im);
            let out = PlanesMut {
                re: &mut panel.out_re,
                im: &mut panel.out_im,
                stride: PANEL_ROWS,
                width,
            };
            stencil_rows(op, n2, PANEL_ROWS, psi.frozen(), out, 0..n);
            let (src, dst) = (
                (&panel.out_re[..], &panel.out_im[..]),
                (&mut self.rhs.re[y0 * n..], &mut self.rhs.im[y0 * n..]),
            );
            transpose_planes(src, PANEL_ROWS, dst, n, n, width);
        }
    }

    /// Power of the field on the grid, `sum |psi|^2 dx^2`.
    pub fn power(&self, field: &Field) -> f64 {
        field.norm_sqr() * self.grid.weight()
    }
}

/// `a (D + V/2)` along one axis: `a = i dz / (4 k0 n0)` (half a step of the operator's factor
/// `i / (2 k0 n0)`), `D` the axis's stretched second difference, `V / 2 = half_k2 (n^2 - n0_sq)`.
#[derive(Debug, Clone, Copy)]
struct HalfStep<'a> {
    axis: &'a Axis,
    a: C64,
    /// `1 / pitch^2`: the axis's differences are in pixels.
    laplacian: f64,
    half_k2: f64,
    n0_sq: f64,
}

impl<'a> HalfStep<'a> {
    /// Half a step `dz` of the operator along `axis` at `k0` and reference index `n0`.
    fn new(axis: &'a Axis, dz: f64, k0: f64, reference: Reference) -> Self {
        let n0 = reference.n0;
        Self {
            axis,
            a: C64::new(0.0, dz / (4.0 * k0 * n0)),
            laplacian: 1.0 / (reference.pitch_um * reference.pitch_um),
            half_k2: 0.5 * k0 * k0,
            n0_sq: n0 * n0,
        }
    }

    /// Row `i`'s `[diagonal, lower, upper]` coefficients of `1 + sign a (D + V/2)`, the diagonal's
    /// part that does not depend on `n^2`, and the slope of its imaginary part in `n^2`: diagonal
    /// `d + i slope n^2`.
    #[inline(always)]
    fn row(&self, i: usize, sign: f64) -> ([C64; 3], f64) {
        let a = self.a * sign;
        let slope = a.im * self.half_k2;
        let b = a * self.laplacian;
        let d = C64::new(1.0, -slope * self.n0_sq) + b * self.axis.diag[i];
        ([d, b * self.axis.lower[i], b * self.axis.upper[i]], slope)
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

multiversion! {
    /// Rows `rows` of `input + a (D + V/2) input` into the rows of `out` from 0, `D` acting across
    /// rows (row `i` mixes rows `i - 1`, `i`, `i + 1`), `V/2` per pixel from `index_squared`
    /// (rows `index_stride` apart).
    fn stencil_rows(
        op: HalfStep,
        index_squared: &[f64],
        index_stride: usize,
        input: Planes,
        out: PlanesMut,
        rows: std::ops::Range<usize>,
    ) => stencil_rows_kernel
}

#[inline(always)]
fn stencil_rows_kernel<const FMA: bool>(
    op: HalfStep,
    index_squared: &[f64],
    index_stride: usize,
    input: Planes,
    out: PlanesMut,
    rows: std::ops::Range<usize>,
) {
    let n = op.axis.diag.len();
    let w = input.width;
    for (o, i) in rows.enumerate() {
        let (coefficients, slope) = op.row(i, 1.0);
        // The first row's lower and the last row's upper coefficient are zero: any row stands in.
        let at = |j: usize| (&input.re[j * input.stride..][..w], &input.im[j * input.stride..][..w]);
        let ((re, im), (below_re, below_im), (above_re, above_im)) =
            (at(i), at(i.saturating_sub(1)), at((i + 1).min(n - 1)));
        let n2 = &index_squared[i * index_stride..][..w];
        let (out_re, out_im) = (&mut out.re[o * out.stride..][..w], &mut out.im[o * out.stride..][..w]);
        let planes = [re, im, below_re, below_im, above_re, above_im];
        stencil_row::<FMA>(coefficients, slope, n2, planes, out_re, out_im);
    }
}

/// One row of [`stencil_rows`]: `out = (d + i slope n^2) psi + l below + u above`. Its slices
/// arrive as arguments, which the compiler knows not to alias: the loop vectorises.
#[inline(always)]
fn stencil_row<const FMA: bool>(
    [d, l, u]: [C64; 3],
    slope: f64,
    n2: &[f64],
    [re, im, below_re, below_im, above_re, above_im]: [&[f64]; 6],
    out_re: &mut [f64],
    out_im: &mut [f64],
) {
    let w = out_re.len();
    let (n2, out_im) = (&n2[..w], &mut out_im[..w]);
    let (re, im, below_re, below_im, above_re, above_im) = (
        &re[..w],
        &im[..w],
        &below_re[..w],
        &below_im[..w],
        &above_re[..w],
        &above_im[..w],
    );
    for x in 0..w {
        let ci = madd::<FMA>(slope, n2[x], d.im);
        let mut r = madd::<FMA>(-ci, im[x], d.re * re[x]);
        r = madd::<FMA>(l.re, below_re[x], madd::<FMA>(-l.im, below_im[x], r));
        out_re[x] = madd::<FMA>(u.re, above_re[x], madd::<FMA>(-u.im, above_im[x], r));
        let mut m = madd::<FMA>(ci, re[x], d.re * im[x]);
        m = madd::<FMA>(l.re, below_im[x], madd::<FMA>(l.im, below_re[x], m));
        out_im[x] = madd::<FMA>(u.re, above_im[x], madd::<FMA>(u.im, above_re[x], m));
    }
}

multiversion! {
    /// Solves `(1 - a (D + V/2)) psi = field` in place, `D` across rows, by the Thomas algorithm
    /// run for all columns at once: for the matrix row `(lower, diagonal, upper)`, pivot
    /// `p_i = diagonal_i - lower_i c'_{i-1}`, `c'_i = upper_i / p_i`,
    /// `g_i = (r_i - lower_i g_{i-1}) / p_i`, then `psi_i = g_i - c'_i psi_{i+1}`.
    /// Column strips narrow enough that a strip's field and factors stay in cache between the
    /// forward and the backward sweep; `factors_re`, `factors_im` hold one strip's `c'`, `[n][STRIP]`.
    fn implicit_rows(
        op: HalfStep,
        index_squared: &[f64],
        index_stride: usize,
        field: &mut PlanesMut,
        factors_re: &mut [f64],
        factors_im: &mut [f64],
    ) => implicit_rows_kernel
}

#[inline(always)]
fn implicit_rows_kernel<const FMA: bool>(
    op: HalfStep,
    index_squared: &[f64],
    index_stride: usize,
    field: &mut PlanesMut,
    factors_re: &mut [f64],
    factors_im: &mut [f64],
) {
    let n = op.axis.diag.len();
    let stride = field.stride;
    let zeros = [0.0; STRIP];
    for first in (0..field.width).step_by(STRIP) {
        let width = STRIP.min(field.width - first);
        for i in 0..n {
            let (coefficients, slope) = op.row(i, -1.0);
            let start = i * stride + first;
            let n2 = &index_squared[i * index_stride + first..][..width];
            let (prev_c, cur_c) = factors_re.split_at_mut(i * STRIP);
            let (prev_ci, cur_ci) = factors_im.split_at_mut(i * STRIP);
            let (cr, ci) = (&mut cur_c[..width], &mut cur_ci[..width]);
            let (prev, cur) = field.re.split_at_mut(start);
            let (prev_im, cur_im) = field.im.split_at_mut(start);
            let (re, im) = (&mut cur[..width], &mut cur_im[..width]);
            // The first row's lower coefficient is zero: zeros stand in for its previous row.
            let ((qr, qi), (gr, gi)) = if i == 0 {
                ((&zeros[..width], &zeros[..width]), (&zeros[..width], &zeros[..width]))
            } else {
                (
                    (
                        &prev_c[(i - 1) * STRIP..][..width],
                        &prev_ci[(i - 1) * STRIP..][..width],
                    ),
                    (&prev[start - stride..][..width], &prev_im[start - stride..][..width]),
                )
            };
            forward_row::<FMA>(coefficients, slope, n2, [qr, qi, gr, gi], [cr, ci], re, im);
        }
        for i in (0..n.saturating_sub(1)).rev() {
            let start = i * stride + first;
            let (cur, next) = field.re.split_at_mut(start + stride);
            let (cur_im, next_im) = field.im.split_at_mut(start + stride);
            let (re, im) = (&mut cur[start..start + width], &mut cur_im[start..start + width]);
            let (nre, nim) = (&next[..width], &next_im[..width]);
            let (cr, ci) = (&factors_re[i * STRIP..][..width], &factors_im[i * STRIP..][..width]);
            backward_row::<FMA>([cr, ci], [nre, nim], re, im);
        }
    }
}

/// One row of the forward sweep of [`implicit_rows`], whose matrix row has diagonal
/// `d + i slope n^2` and off-diagonals `lower`, `u`: from the previous row's factors `q` and
/// solution `g`, this row's factors `c'` and solution.
#[inline(always)]
fn forward_row<const FMA: bool>(
    [d, lower, u]: [C64; 3],
    slope: f64,
    n2: &[f64],
    [qr, qi, gr, gi]: [&[f64]; 4],
    [cr, ci]: [&mut [f64]; 2],
    re: &mut [f64],
    im: &mut [f64],
) {
    let w = re.len();
    let (n2, qr, qi, gr, gi) = (&n2[..w], &qr[..w], &qi[..w], &gr[..w], &gi[..w]);
    let (cr, ci, im) = (&mut cr[..w], &mut ci[..w], &mut im[..w]);
    let l = -lower;
    for x in 0..w {
        let pr = madd::<FMA>(l.re, qr[x], madd::<FMA>(-l.im, qi[x], d.re));
        let pi = madd::<FMA>(l.re, qi[x], madd::<FMA>(l.im, qr[x], madd::<FMA>(slope, n2[x], d.im)));
        let r = madd::<FMA>(l.re, gr[x], madd::<FMA>(-l.im, gi[x], re[x]));
        let m = madd::<FMA>(l.re, gi[x], madd::<FMA>(l.im, gr[x], im[x]));
        let scale = 1.0 / madd::<FMA>(pr, pr, pi * pi);
        let (inv_r, inv_i) = (pr * scale, -pi * scale);
        cr[x] = madd::<FMA>(u.re, inv_r, -(u.im * inv_i));
        ci[x] = madd::<FMA>(u.re, inv_i, u.im * inv_r);
        re[x] = madd::<FMA>(r, inv_r, -(m * inv_i));
        im[x] = madd::<FMA>(r, inv_i, m * inv_r);
    }
}

/// One row of the backward sweep of [`implicit_rows`]: `psi -= c' psi_next`.
#[inline(always)]
fn backward_row<const FMA: bool>([cr, ci]: [&[f64]; 2], [nre, nim]: [&[f64]; 2], re: &mut [f64], im: &mut [f64]) {
    let w = re.len();
    let (cr, ci, nre, nim, im) = (&cr[..w], &ci[..w], &nre[..w], &nim[..w], &mut im[..w]);
    for x in 0..w {
        re[x] = madd::<FMA>(-cr[x], nre[x], madd::<FMA>(ci[x], nim[x], re[x]));
        im[x] = madd::<FMA>(-cr[x], nim[x], madd::<FMA>(-ci[x], nre[x], im[x]));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The matrix `1 + sign a (D + V/2)` of one line (row `j` along x, or column `j` along y),
    /// dense.
    fn line_matrix(op: &HalfStep, n2: &[f64], n: usize, j: usize, along_x: bool, sign: f64) -> Vec<Vec<C64>> {
        let mut m = vec![vec![C64::default(); n]; n];
        for (i, row) in m.iter_mut().enumerate() {
            let p = if along_x { j * n + i } else { i * n + j };
            row[i] = 1.0 + sign * op.a * (op.laplacian * op.axis.diag[i] + op.half_k2 * (n2[p] - op.n0_sq));
            if i > 0 {
                row[i - 1] = sign * op.a * op.laplacian * op.axis.lower[i];
            }
            if i + 1 < n {
                row[i + 1] = sign * op.a * op.laplacian * op.axis.upper[i];
            }
        }
        m
    }

    fn line(n: usize, j: usize, along_x: bool) -> Vec<usize> {
        (0..n).map(|i| if along_x { j * n + i } else { i * n + j }).collect()
    }

    /// `(1 + a (D + V/2)) psi` along x (`along_x`) or y, plainly.
    fn apply(op: &HalfStep, n2: &[f64], psi: &[C64], n: usize, along_x: bool) -> Vec<C64> {
        let mut out = vec![C64::default(); n * n];
        for j in 0..n {
            let m = line_matrix(op, n2, n, j, along_x, 1.0);
            let idx = line(n, j, along_x);
            for (i, &p) in idx.iter().enumerate() {
                out[p] = idx.iter().enumerate().map(|(c, &q)| m[i][c] * psi[q]).sum();
            }
        }
        out
    }

    /// Solves `(1 - a (D + V/2)) chi = psi` along one axis by dense Gaussian elimination, plainly.
    fn solve(op: &HalfStep, n2: &[f64], psi: &[C64], n: usize, along_x: bool) -> Vec<C64> {
        let mut out = vec![C64::default(); n * n];
        for j in 0..n {
            let mut m = line_matrix(op, n2, n, j, along_x, -1.0);
            let idx = line(n, j, along_x);
            let mut r: Vec<C64> = idx.iter().map(|&p| psi[p]).collect();
            for c in 0..n {
                let (pivot_rows, rest) = m.split_at_mut(c + 1);
                let pivot = &pivot_rows[c];
                for (i, row) in rest.iter_mut().enumerate() {
                    let f = row[c] / pivot[c];
                    for (x, &v) in row[c..].iter_mut().zip(&pivot[c..]) {
                        *x -= f * v;
                    }
                    let v = r[c];
                    r[c + 1 + i] -= f * v;
                }
            }
            for i in (0..n).rev() {
                let tail: C64 = (i + 1..n).map(|k| m[i][k] * r[k]).sum();
                r[i] = (r[i] - tail) / m[i][i];
            }
            for (i, &p) in idx.iter().enumerate() {
                out[p] = r[i];
            }
        }
        out
    }

    /// The vectorised panels and strips compute exactly the factors
    /// `C_Y(1/2; b_2) C_X(m_1) C_Y(1; b_1) C_X(m_0) C_Y(1/2; b_0)` written plainly, absorbing
    /// layers included, on a grid that is not a multiple of the panel.
    #[test]
    fn a_run_equals_the_plain_factors() {
        let settings = BpmSettings {
            dx_um: 1.0,
            dz_um: 30.0,
            width_um: 37.0,
            pml_cells: 4,
            ..BpmSettings::default()
        };
        let mut prop = Propagator::new(&settings, 1.55, 1.45).unwrap();
        let n = prop.grid().nx;
        let profile = |seed: usize| -> Vec<f64> {
            (0..n * n)
                .map(|p| 1.45f64.powi(2) + 0.01 * (((p + seed) * 7 % 13) as f64 / 13.0))
                .collect()
        };
        let psi: Vec<C64> = (0..n * n)
            .map(|p| C64::new(((p * 5 % 11) as f64).sin(), ((p * 3 % 17) as f64).cos()))
            .collect();
        let m = [profile(3), profile(4)];
        let mean: Vec<f64> = m[0].iter().zip(&m[1]).map(|(a, b)| 0.5 * (a + b)).collect();
        let b = [profile(0), mean, profile(2)];
        let reference = Reference {
            n0: prop.n0,
            pitch_um: 1.0,
        };
        {
            let ops = |w: f64| HalfStep::new(&prop.axis, w * settings.dz_um, prop.k0, reference);
            let (full, half) = (ops(1.0), ops(0.5));
            let factor = |v: &[C64], n2: &[f64], op: &HalfStep, along_x: bool| {
                apply(op, n2, &solve(op, n2, v, n, along_x), n, along_x)
            };
            let mut want = factor(&psi, &b[0], &half, false);
            want = factor(&factor(&want, &m[0], &full, true), &b[1], &full, false);
            want = factor(&factor(&want, &m[1], &full, true), &b[2], &half, false);
            let mut field = Field::from_complex(n, &psi);
            let mut index_at = |point: StepPoint, out: &mut [f64]| {
                match point {
                    StepPoint::Boundary(k) => out.copy_from_slice(&b[k]),
                    StepPoint::Midpoint(k) => out.copy_from_slice(&m[k]),
                }
                Reference {
                    n0: 1.45,
                    pitch_um: 1.0,
                }
            };
            let dz = settings.dz_um;
            prop.propagate(&mut field, &[dz, dz], &mut index_at, &mut |_| {});
            let got = field.to_complex();
            let worst = got.iter().zip(&want).map(|(a, b)| (a - b).norm()).fold(0.0, f64::max);
            assert!(worst < 1e-12, "off by {worst:e}");
        }
    }
}
