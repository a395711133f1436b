//! An infinitely extending frozen-flow phase screen with von Karman statistics, after Assemat,
//! Wilson & Gendron 2006 (Opt. Express 14, 988).
//!
//! The screen is stored on `n + 2` x `n + 2` pixels (the `n x n` pupil plus a one-pixel margin for
//! the sub-pixel interpolation). It starts as an exact von Karman draw (circulant embedding of the
//! covariance in a periodic grid, Dietrich & Newsam 1997, about `3.4 L0` across so that it is
//! positive definite). As the wind
//! uncovers one side, a new line `X` of pixels is drawn conditioned on a stencil `Z` of existing
//! ones: `X = A Z + B b`, `A = C_XZ C_ZZ^-1`, `B B^T = C_XX - A C_ZX`, `b` standard normals. The
//! stencil is the last two lines entirely plus older lines at depths 4, 8, 16, ... sampled ever more
//! sparsely (a pixel every depth / 2), which carries the large scales. The covariance is isotropic,
//! so one pair `A`, `B` serves all four sides.

use std::sync::Arc;

use faer::linalg::matmul::matmul;
use faer::linalg::solvers::Solve;
use faer::{Accum, Mat, Par, Side};
use num_complex::Complex64 as C64;
use rand::SeedableRng;
use rand::rngs::StdRng;
use rand_distr::{Distribution, StandardNormal};
use rustfft::{Fft, FftPlanner};
use serde::{Deserialize, Serialize};

use crate::error::{Result, parameter_error, require_positive};
use crate::von_karman::VonKarman;

const ORIGIN: &str = "phase screen";

/// Lines next to the new one that the stencil takes entirely.
const FULL_LINES: usize = 2;

/// Largest pupil side accepted (the precomputation grows as the cube of it).
const MAX_PIXELS: usize = 1024;

/// Largest side of the periodic grid of the initial draw (its arrays take `40 side^2` bytes).
const MAX_EMBEDDING: usize = 4096;

/// One frozen-flow turbulent layer seen on the pupil grid.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScreenSpec {
    /// Pupil pixels across: the phase is `pixels x pixels`, cell-centred.
    pub pixels: usize,
    /// Pixel pitch (m).
    pub pixel_m: f64,
    /// Fried parameter (m) at the wavelength of the phase.
    pub r0_m: f64,
    /// Outer scale (m).
    pub outer_scale_m: f64,
    /// Wind velocity `[vx, vy]` (m/s): the phase pattern moves along it.
    pub velocity_m_per_s: [f64; 2],
}

impl ScreenSpec {
    /// Checks every field: `pixels` in 4..=1024, lengths positive and finite, velocity finite.
    pub fn validate(&self) -> Result<()> {
        if !(4..=MAX_PIXELS).contains(&self.pixels) {
            return Err(parameter_error(ORIGIN, "pixels", self.pixels, "4 to 1024"));
        }
        for (what, value) in [
            ("pixel_m", self.pixel_m),
            ("r0_m", self.r0_m),
            ("outer_scale_m", self.outer_scale_m),
        ] {
            require_positive(ORIGIN, what, value, "a positive finite length")?;
        }
        for (what, value) in [
            ("velocity_m_per_s[0]", self.velocity_m_per_s[0]),
            ("velocity_m_per_s[1]", self.velocity_m_per_s[1]),
        ] {
            if !value.is_finite() {
                return Err(parameter_error(ORIGIN, what, value, "a finite speed"));
            }
        }
        Ok(())
    }

    /// The layer's von Karman statistics.
    pub fn statistics(&self) -> VonKarman {
        VonKarman::new(self.r0_m, self.outer_scale_m)
    }
}

/// The infinitely extending screen: exact von Karman initial draw, Assemat et al. 2006 extrusion,
/// frozen flow with bilinear sub-pixel interpolation.
pub struct InfinitePhaseScreen {
    spec: ScreenSpec,
    /// Stored pixels across, `pixels + 2`.
    size: usize,
    /// Ring buffer, row-major `[y][x]`: world pixel `(wx, wy)` lives at `(wy mod size, wx mod size)`.
    buffer: Vec<f64>,
    /// World index `[x, y]` of the first stored column and row.
    origin: [i64; 2],
    /// Total displacement of the pattern (pixels).
    shift_px: [f64; 2],
    rng: StdRng,
    tables: Tables,
    /// `[Z; b]`, the stencil values then the standard normals of one new line.
    line_input: Mat<f64>,
    new_line: Mat<f64>,
    along_offsets: Vec<usize>,
    normal_offsets: Vec<usize>,
}

impl std::fmt::Debug for InfinitePhaseScreen {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("InfinitePhaseScreen")
            .field("spec", &self.spec)
            .field("shift_px", &self.shift_px)
            .field("stencil_pixels", &self.tables.stencil.len())
            .field("embedding_size", &self.tables.embedding_size)
            .finish()
    }
}

/// What depends on the statistics and the grid only.
struct Tables {
    /// `(along, depth)` of the stencil pixels: `depth` lines back from the new line (1 = adjacent).
    stencil: Vec<(usize, usize)>,
    /// `[A B]`, `size x (stencil + size)`: a new line is `[A B] [Z; b]`.
    ab: Mat<f64>,
    /// Side of the periodic grid of the circulant embedding.
    embedding_size: usize,
    /// `sqrt(eigenvalue) / embedding_size` of the embedded covariance, row-major.
    embedding_scale: Vec<f64>,
    fft: Arc<dyn Fft<f64>>,
}

impl InfinitePhaseScreen {
    /// A screen drawn from `seed` (the same seed gives the same screen and the same flow).
    /// Precomputes `[A B]` and the embedding: for the paper's system (120 px of 8.3 cm, L0 = 50 m)
    /// a 2048-pixel periodic grid, about 1 s, 170 MB while building and 32 MB kept.
    pub fn new(spec: &ScreenSpec, seed: u64) -> Result<Self> {
        spec.validate()?;
        clear_upper_vector_state();
        let size = spec.pixels + 2;
        let statistics = spec.statistics();
        let covariance = CovarianceTable::new(&statistics, spec.pixel_m, 2 * size);
        let stencil = make_stencil(size);
        let ab = extrusion_matrices(&stencil, size, &covariance, spec)?;
        let (embedding_size, embedding_scale) = circulant_embedding(size, &covariance, &statistics, spec)?;
        let fft = FftPlanner::new().plan_fft_forward(embedding_size);
        let tables = Tables {
            ab,
            embedding_size,
            embedding_scale,
            fft,
            stencil,
        };
        let mut screen = Self {
            spec: spec.clone(),
            size,
            buffer: vec![0.0; size * size],
            origin: [-1, -1],
            shift_px: [0.0; 2],
            rng: StdRng::seed_from_u64(seed),
            line_input: Mat::zeros(tables.stencil.len() + size, 1),
            new_line: Mat::zeros(size, 1),
            along_offsets: Vec::with_capacity(size),
            normal_offsets: Vec::with_capacity(size + 1),
            tables,
        };
        screen.reseed(seed);
        Ok(screen)
    }

    /// Restarts at zero displacement with the screen that `new(spec, seed)` would draw, reusing the
    /// precomputed matrices and embedding (independent realisations at the cost of one FFT).
    pub fn reseed(&mut self, seed: u64) {
        clear_upper_vector_state();
        self.rng = StdRng::seed_from_u64(seed);
        self.origin = [-1, -1];
        self.shift_px = [0.0; 2];
        let m = self.tables.embedding_size;
        let mut field: Vec<C64> = self
            .tables
            .embedding_scale
            .iter()
            .map(|&s| {
                let re: f64 = StandardNormal.sample(&mut self.rng);
                let im: f64 = StandardNormal.sample(&mut self.rng);
                C64::new(s * re, s * im)
            })
            .collect();
        // The real part of the 2-D DFT of the scaled white noise has exactly the embedded
        // covariance; only the first `size` columns of the column transform are needed.
        self.tables.fft.process(&mut field);
        let mut columns = vec![C64::new(0.0, 0.0); self.size * m];
        for (x, column) in columns.chunks_exact_mut(m).enumerate() {
            for (y, value) in column.iter_mut().enumerate() {
                *value = field[y * m + x];
            }
        }
        self.tables.fft.process(&mut columns);
        let size = self.size;
        for y in 0..size {
            for x in 0..size {
                let (sx, sy) = (
                    self.slot(self.origin[0] + x as i64),
                    self.slot(self.origin[1] + y as i64),
                );
                self.buffer[sy * size + sx] = columns[x * m + y].re;
            }
        }
    }

    /// The specification the screen was made from.
    pub fn spec(&self) -> &ScreenSpec {
        &self.spec
    }

    /// Pupil pixels across.
    pub fn pixels(&self) -> usize {
        self.spec.pixels
    }

    /// Total displacement of the pattern `[x, y]` (m) since the start.
    pub fn shift_m(&self) -> [f64; 2] {
        [
            self.shift_px[0] * self.spec.pixel_m,
            self.shift_px[1] * self.spec.pixel_m,
        ]
    }

    /// Moves the pattern by `velocity * dt_s` (frozen flow), drawing the lines the wind uncovers
    /// (one `O(n * stencil)` product each). A negative `dt_s` moves it back over fresh turbulence:
    /// the pixels that left are not restored.
    pub fn advance(&mut self, dt_s: f64) -> Result<()> {
        clear_upper_vector_state();
        if !dt_s.is_finite() {
            return Err(parameter_error(ORIGIN, "dt_s", dt_s, "a finite time step"));
        }
        for axis in 0..2 {
            self.shift_px[axis] += self.spec.velocity_m_per_s[axis] * dt_s / self.spec.pixel_m;
            // The pupil reads world pixels floor(-shift) .. floor(-shift) + n: keep them stored.
            let target = (-self.shift_px[axis]).floor() as i64 - 1;
            while self.origin[axis] > target {
                self.extrude(axis, true);
            }
            while self.origin[axis] < target {
                self.extrude(axis, false);
            }
        }
        Ok(())
    }

    /// Writes the `pixels x pixels` phase (rad, row-major `[y][x]`) at the current position, by
    /// bilinear interpolation between stored pixels.
    ///
    /// # Panics
    /// If `out.len() != pixels * pixels`.
    pub fn phase_into(&self, out: &mut [f64]) {
        let n = self.spec.pixels;
        assert_eq!(
            out.len(),
            n * n,
            "phase_into: output of length {} for a {n} x {n} screen",
            out.len()
        );
        clear_upper_vector_state();
        let size = self.size;
        // The pupil reads world pixels `first .. first + n` on each axis, with weights `1 - frac`, `frac`.
        let corner = |axis: usize| {
            let u = -self.shift_px[axis];
            (u.floor() as i64, u - u.floor())
        };
        let ((first_x, ax), (first_y, ay)) = (corner(0), corner(1));
        // Unwrap the ring: stored row `y` as the contiguous world columns `first_x ..= first_x + n`.
        let start = self.slot(first_x);
        let unwrap = |y: i64, into: &mut Vec<f64>| {
            let row = &self.buffer[self.slot(y) * size..][..size];
            into.clear();
            into.extend_from_slice(&row[start..(start + n + 1).min(size)]);
            into.extend_from_slice(&row[..(start + n + 1).saturating_sub(size)]);
        };
        let (mut low, mut high) = (Vec::with_capacity(n + 1), Vec::with_capacity(n + 1));
        unwrap(first_y, &mut low);
        for (y, out_row) in out.chunks_exact_mut(n).enumerate() {
            unwrap(first_y + y as i64 + 1, &mut high);
            let pairs = low[..n].iter().zip(&low[1..]).zip(high[..n].iter().zip(&high[1..]));
            for (value, ((l0, l1), (h0, h1))) in out_row.iter_mut().zip(pairs) {
                let bottom = l0 + ax * (l1 - l0);
                let top = h0 + ax * (h1 - h0);
                *value = bottom + ay * (top - bottom);
            }
            std::mem::swap(&mut low, &mut high);
        }
    }

    /// The phase at the current position, as [`Self::phase_into`] writes it.
    pub fn phase(&self) -> Vec<f64> {
        let mut out = vec![0.0; self.spec.pixels * self.spec.pixels];
        self.phase_into(&mut out);
        out
    }

    fn slot(&self, world: i64) -> usize {
        world.rem_euclid(self.size as i64) as usize
    }

    /// Draws one new line along `axis` (0: a column, 1: a row) on its low or high side, dropping
    /// the line at the opposite side.
    fn extrude(&mut self, axis: usize, low: bool) {
        let size = self.size;
        let new = if low {
            self.origin[axis] - 1
        } else {
            self.origin[axis] + size as i64
        };
        // Buffer offsets of the `size` pixels along the line and of the lines `0 ..= size` deep.
        let (along_stride, normal_stride) = if axis == 0 { (size, 1) } else { (1, size) };
        let across = self.slot(self.origin[1 - axis]);
        self.along_offsets.clear();
        self.along_offsets
            .extend((0..size).map(|j| (across + j) % size * along_stride));
        let first = self.slot(new);
        self.normal_offsets.clear();
        self.normal_offsets.extend((0..=size).map(|d| {
            let slot = if low {
                (first + d) % size
            } else {
                (first + size - d) % size
            };
            slot * normal_stride
        }));
        let (stencil_values, noise) = self
            .line_input
            .col_as_slice_mut(0)
            .split_at_mut(self.tables.stencil.len());
        for (value, &(along, depth)) in stencil_values.iter_mut().zip(&self.tables.stencil) {
            *value = self.buffer[self.along_offsets[along] + self.normal_offsets[depth]];
        }
        for value in noise {
            *value = StandardNormal.sample(&mut self.rng);
        }
        matmul(
            &mut self.new_line,
            Accum::Replace,
            &self.tables.ab,
            &self.line_input,
            1.0,
            Par::Seq,
        );
        clear_upper_vector_state();
        let line = self.normal_offsets[0];
        for (&offset, &value) in self.along_offsets.iter().zip(self.new_line.col_as_slice(0)) {
            self.buffer[offset + line] = value;
        }
        self.origin[axis] += if low { -1 } else { 1 };
    }
}

/// faer's wide-vector kernels can return with the upper halves of the vector registers dirty, and
/// until a `vzeroupper` every SSE instruction after them (all of this crate's scalar code, built for
/// baseline x86-64) pays a state-transition penalty: on this project's AVX-512 machines scalar loops
/// run 20 to 30 times slower. The screen clears that state after its own faer calls and on entry to
/// its per-frame methods.
#[inline]
fn clear_upper_vector_state() {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx") {
        // SAFETY: AVX is present, so `vzeroupper` exists; it zeroes bits 128 and up of the vector
        // registers, and all 16 are declared clobbered so the compiler keeps nothing live in them.
        unsafe {
            std::arch::asm!(
                "vzeroupper",
                out("xmm0") _, out("xmm1") _, out("xmm2") _, out("xmm3") _,
                out("xmm4") _, out("xmm5") _, out("xmm6") _, out("xmm7") _,
                out("xmm8") _, out("xmm9") _, out("xmm10") _, out("xmm11") _,
                out("xmm12") _, out("xmm13") _, out("xmm14") _, out("xmm15") _,
                options(nomem, nostack, preserves_flags),
            )
        };
    }
}

/// Covariance at pixel offsets `(dx, dy)`, `0 <= dx, dy < extent`, tabulated once.
struct CovarianceTable {
    extent: usize,
    values: Vec<f64>,
}

impl CovarianceTable {
    fn new(statistics: &VonKarman, pixel_m: f64, extent: usize) -> Self {
        let mut values = vec![0.0; extent * extent];
        for dy in 0..extent {
            for dx in 0..=dy {
                let c = statistics.covariance(pixel_m * (dx as f64).hypot(dy as f64));
                values[dy * extent + dx] = c;
                values[dx * extent + dy] = c;
            }
        }
        Self { extent, values }
    }

    fn at(&self, dx: usize, dy: usize) -> f64 {
        self.values[dy * self.extent + dx]
    }
}

/// The last `FULL_LINES` lines entirely, then lines at depths 4, 8, 16, ... (and the deepest
/// stored line) with a pixel every `depth / 2` along them, both ends included.
fn make_stencil(size: usize) -> Vec<(usize, usize)> {
    let mut stencil: Vec<(usize, usize)> = (1..=FULL_LINES).flat_map(|d| (0..size).map(move |j| (j, d))).collect();
    let mut depth = 2 * FULL_LINES;
    loop {
        let depth_here = depth.min(size);
        let spacing = (depth_here / 2).max(1);
        stencil.extend((0..size).step_by(spacing).map(|j| (j, depth_here)));
        if (size - 1) % spacing != 0 {
            stencil.push((size - 1, depth_here));
        }
        if depth_here == size {
            break;
        }
        depth *= 2;
    }
    stencil
}

/// `[A B]` with `A = C_XZ C_ZZ^-1` (`size x stencil`) and `B B^T = C_XX - A C_ZX` (`size x size`),
/// from a Cholesky solve and an eigendecomposition whose tiny negative eigenvalues are set to 0.
fn extrusion_matrices(
    stencil: &[(usize, usize)],
    size: usize,
    covariance: &CovarianceTable,
    spec: &ScreenSpec,
) -> Result<Mat<f64>> {
    let s = stencil.len();
    let c_zz = Mat::from_fn(s, s, |i, k| {
        let (ji, di) = stencil[i];
        let (jk, dk) = stencil[k];
        covariance.at(ji.abs_diff(jk), di.abs_diff(dk))
    });
    let c_zx = Mat::from_fn(s, size, |i, k| {
        let (ji, di) = stencil[i];
        covariance.at(ji.abs_diff(k), di)
    });
    let ill_posed = |expected: &str| {
        parameter_error(
            ORIGIN,
            "outer_scale_m / pixel_m",
            spec.outer_scale_m / spec.pixel_m,
            expected,
        )
    };
    let llt = c_zz.llt(Side::Lower).map_err(|_| {
        ill_posed("a ratio small enough for the stencil covariance to be numerically positive definite")
    })?;
    // A^T = C_ZZ^-1 C_ZX.
    let a_t = llt.solve(&c_zx);
    clear_upper_vector_state();
    let conditional = Mat::from_fn(size, size, |i, k| {
        let mut v = covariance.at(i.abs_diff(k), 0);
        for z in 0..s {
            v -= 0.5 * (c_zx[(z, i)] * a_t[(z, k)] + c_zx[(z, k)] * a_t[(z, i)]);
        }
        v
    });
    let eigen = conditional
        .self_adjoint_eigen(Side::Lower)
        .map_err(|_| ill_posed("a ratio for which the conditional covariance has an eigendecomposition"))?;
    clear_upper_vector_state();
    let (u, lambda) = (eigen.U(), eigen.S().column_vector());
    Ok(Mat::from_fn(size, s + size, |i, k| {
        if k < s {
            a_t[(k, i)]
        } else {
            u[(i, k - s)] * lambda[k - s].max(0.0).sqrt()
        }
    }))
}

/// Side of the periodic grid and the scale `sqrt(eigenvalue) / side` of each of its frequencies for
/// an exact draw of `size x size` pixels (circulant embedding, Dietrich & Newsam 1997). Truncating
/// the covariance at half the side leaves negative eigenvalues until the side is about `3.4 L0`;
/// they are set to 0 once that changes no covariance by more than `1e-4` of the one-pixel
/// structure function. Sides `2^k` and `3 2^k` from `max(2 size, 3 L0 / pixel_m)` up are tried.
fn circulant_embedding(
    size: usize,
    covariance: &CovarianceTable,
    statistics: &VonKarman,
    spec: &ScreenSpec,
) -> Result<(usize, Vec<f64>)> {
    let tolerance = 1e-4 * statistics.structure_function(spec.pixel_m);
    let sides = (3..)
        .flat_map(|k| [1usize << k, 3 << (k - 1)])
        .take_while(|&m| m <= MAX_EMBEDDING);
    let start = (2 * size).max((3.0 * spec.outer_scale_m / spec.pixel_m).min(MAX_EMBEDDING as f64) as usize);
    for m in sides.filter(|&m| m >= start) {
        let half = m / 2;
        let table;
        let table = if half < covariance.extent {
            covariance
        } else {
            table = CovarianceTable::new(statistics, spec.pixel_m, half + 1);
            &table
        };
        let mut field: Vec<C64> = (0..m * m)
            .map(|k| {
                let (y, x) = (k / m, k % m);
                C64::new(table.at(x.min(m - x), y.min(m - y)), 0.0)
            })
            .collect();
        let fft = FftPlanner::new().plan_fft_forward(m);
        fft2(&mut field, m, fft.as_ref());
        // Zeroing the negative eigenvalues changes each covariance by at most their sum / m^2.
        let negative: f64 = field.iter().map(|e| (-e.re).max(0.0)).sum::<f64>() / (m * m) as f64;
        if negative <= tolerance {
            let scale = field.iter().map(|e| e.re.max(0.0).sqrt() / m as f64).collect();
            return Ok((m, scale));
        }
    }
    Err(parameter_error(
        ORIGIN,
        "outer_scale_m / pixel_m",
        spec.outer_scale_m / spec.pixel_m,
        "at most about 1200 (the exact initial draw embeds the covariance in a periodic grid of at most 4096 pixels)",
    ))
}

/// In-place 2-D DFT of a row-major `m x m` array.
fn fft2(data: &mut [C64], m: usize, fft: &dyn Fft<f64>) {
    fft.process(data);
    let mut transposed = vec![C64::new(0.0, 0.0); m * m];
    for y in 0..m {
        for x in 0..m {
            transposed[x * m + y] = data[y * m + x];
        }
    }
    fft.process(&mut transposed);
    for y in 0..m {
        for x in 0..m {
            data[y * m + x] = transposed[x * m + y];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn embedding_reproduces_the_covariance_on_the_window() {
        for (pixels, pixel_m, outer_scale_m) in [(30, 0.1, 20.0), (120, 10.0 / 120.0, 50.0)] {
            let spec = ScreenSpec {
                pixels,
                pixel_m,
                r0_m: 0.1,
                outer_scale_m,
                velocity_m_per_s: [1.0, 0.0],
            };
            let (statistics, size) = (spec.statistics(), pixels + 2);
            let table = CovarianceTable::new(&statistics, pixel_m, 2 * size);
            let (m, scale) = circulant_embedding(size, &table, &statistics, &spec).unwrap();
            // The covariance the draw has: the DFT of the kept eigenvalues / m^2.
            let mut implied: Vec<C64> = scale.iter().map(|s| C64::new(s * s, 0.0)).collect();
            fft2(&mut implied, m, FftPlanner::new().plan_fft_forward(m).as_ref());
            let d1 = statistics.structure_function(pixel_m);
            let mut worst: f64 = 0.0;
            for dy in 0..size {
                for dx in 0..size {
                    worst = worst.max((implied[dy * m + dx].re - table.at(dx, dy)).abs());
                }
            }
            eprintln!(
                "{pixels} px: side {m}, largest covariance error {:.2e} D(1 px)",
                worst / d1
            );
            assert!(
                worst < 1e-4 * d1,
                "{pixels} px: covariance error {:.2e} D(1 px), side {m}",
                worst / d1
            );
        }
    }

    #[test]
    fn stencil_covers_near_lines_fully_and_far_ones_sparsely() {
        let stencil = make_stencil(122);
        for d in 1..=FULL_LINES {
            assert_eq!(stencil.iter().filter(|&&(_, depth)| depth == d).count(), 122);
        }
        let depths: Vec<usize> = {
            let mut d: Vec<usize> = stencil.iter().map(|&(_, depth)| depth).collect();
            d.dedup();
            d
        };
        assert_eq!(depths, vec![1, 2, 4, 8, 16, 32, 64, 122]);
        assert!(stencil.contains(&(121, 122)) && stencil.contains(&(0, 122)));
        assert!(stencil.len() < 400, "{}", stencil.len());
    }
}
