//! The modulated pyramid wavefront sensor (Ragazzoni 1996), simulated with FFTs.
//!
//! The pupil field `E` (n x n pixels) is zero-padded to `M = q n` and Fourier transformed to the
//! focal plane, sampled at `lambda / (q D)`. The pyramid is the phase mask
//! `exp(-2 pi i s (|u| + |v|) / M)` (`u, v` focal pixels from the apex, `s = M / 4`): each facet
//! is a tilt that sends its quadrant of the focal plane to one of four pupil images, centred
//! `q D / 2` apart in the `M x M` output plane. Modulation moves the PSF around a circle of
//! radius `r_mod` (in `lambda / D`) in `steps` positions; we move the mask instead, which leaves
//! every output intensity unchanged (the two differ by a tilt of the output field), so one
//! forward transform serves every step. The mask is separable, so the steps that share its y
//! displacement (`k` and `steps / 2 - k`) share the inverse transforms along y too. The focal
//! plane is sampled at half-integer pixels from the apex, so no sample sits on a facet edge. The image is the sum of the steps' intensities.
//!
//! Detector pixels bin the pupil images `b x b`. The signal is the detector's valid pixels (inside
//! the four pupil footprints) divided by the total flux, minus the same for a flat wavefront.
//! The FFTs run in single precision: intensities to about 1e-6 relative. With a photon budget
//! ([`ModulatedPyramid::signal_with_photons`]) each detector pixel is a Poisson count of its
//! share of the frame's photons, normalised by the counted total.

use std::sync::{Arc, Mutex};

use lantern_model::shot_noise::draw_photon_counts;
use lantern_model::transpose::transpose_block;
use num_complex::{Complex32 as C32, Complex64 as C64};
use rand::rngs::StdRng;
use rayon::prelude::*;
use rustfft::{Fft, FftPlanner};
use serde::{Deserialize, Serialize};

use crate::error::{Result, parameter_error};
use crate::pupil::Pupil;

/// Optical and detector parameters of the pyramid.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PyramidSpec {
    /// Modulation radius in `lambda / D` (paper: 5).
    pub modulation_radius_lambda_over_d: f64,
    /// Modulation positions per cycle (paper: 12).
    pub modulation_steps: usize,
    /// Focal-plane sampling `q` (pixels per `lambda / D`); the pupil images are `q D / 2` apart
    /// (the paper's code: 2, its pyramid's separation D).
    pub focal_sampling: usize,
    /// Pupil pixels per detector pixel along each axis.
    pub detector_binning: usize,
}

impl Default for PyramidSpec {
    fn default() -> Self {
        Self {
            modulation_radius_lambda_over_d: 5.0,
            modulation_steps: 12,
            focal_sampling: 2,
            detector_binning: 2,
        }
    }
}

/// Pupil-image windows on each axis: their first output pixel.
fn window_starts(m: usize, n: usize) -> [usize; 2] {
    [m / 4 - n / 2, 3 * m / 4 - n / 2]
}

/// Pyramid phase along one axis at FFT index `u` for a mask displaced by `offset` pixels.
fn facet_phasors(m: usize, offset: f64) -> Vec<C32> {
    let s = m as f64 / 4.0;
    (0..m)
        .map(|u| {
            let f = if u < m / 2 { u as f64 } else { u as f64 - m as f64 } + 0.5;
            let phase = -2.0 * std::f64::consts::PI * s * (f + offset).abs() / m as f64;
            C32::new(phase.cos() as f32, phase.sin() as f32)
        })
        .collect()
}

/// The modulation steps that share one displacement of the mask along y: the transforms along y
/// of the masked focal field are the same for all of them, so they are done once.
struct StepGroup {
    /// The mask's factor along the focal y axis.
    y: Vec<C32>,
    /// The mask's factor along x, one per step of the group.
    x: Vec<Vec<C32>>,
}

/// Rows of the output plane that one strip of the passes carries through the first-level cache.
const STRIP_ROWS: usize = 8;

/// Buffers of one worker, kept between frames so that no frame allocates (or page-faults).
struct Scratch {
    /// `M x M`: the padded pupil; then, in its first rows, a strip of a modulation step's masked
    /// field and its transform.
    work: Vec<C32>,
    /// `[2 n, M]`: the columns of `work` inside the pupil images, as rows (shared by a group).
    gathered: Vec<C32>,
    fft: Vec<C32>,
    /// The four pupil images `[4, n, n]` summed over the steps.
    images: Vec<f32>,
}

lantern_model::multiversion! {
    /// Every `m`-long row of `out` is the same row of `a` times `b`, elementwise.
    fn multiply_rows(out: &mut [C32], a: &[C32], b: &[C32]) => multiply_rows_kernel
}

#[inline(always)]
fn multiply_rows_kernel<const FMA: bool>(out: &mut [C32], a: &[C32], b: &[C32]) {
    for (row, focal) in out.chunks_exact_mut(b.len()).zip(a.chunks_exact(b.len())) {
        for ((o, x), y) in row.iter_mut().zip(focal).zip(b) {
            *o = C32::new(x.re * y.re - x.im * y.im, x.re * y.im + x.im * y.re);
        }
    }
}

lantern_model::multiversion! {
    /// Adds `|z|^2` of the pupil-image windows of `rows` (output rows `first_row..` of the `2 n`
    /// inside the pupil images, each `m` long, windows starting at columns `starts`) into the
    /// unbinned `images` `[4, n, n]`.
    fn accumulate_windows(rows: &[C32], first_row: usize, m: usize, n: usize, starts: [usize; 2], images: &mut [f32]) => accumulate_kernel
}

#[inline(always)]
fn accumulate_kernel<const FMA: bool>(
    rows: &[C32],
    first_row: usize,
    m: usize,
    n: usize,
    starts: [usize; 2],
    images: &mut [f32],
) {
    for (r, row) in rows.chunks_exact(m).enumerate() {
        let (qy, iy) = ((first_row + r) / n, (first_row + r) % n);
        for (qx, start) in starts.into_iter().enumerate() {
            let image = &mut images[((2 * qy + qx) * n + iy) * n..][..n];
            for (pixel, z) in image.iter_mut().zip(&row[start..start + n]) {
                *pixel += z.re * z.re + z.im * z.im;
            }
        }
    }
}

/// A modulated pyramid on a given pupil.
pub struct ModulatedPyramid {
    spec: PyramidSpec,
    n: usize,
    m: usize,
    fft: Arc<dyn Fft<f32>>,
    ifft: Arc<dyn Fft<f32>>,
    /// `exp(-i pi x / M)` per padded index: samples the focal plane half a pixel off the apex.
    half_pixel_tilt: Vec<C32>,
    /// The modulation steps, grouped by the mask's displacement along y.
    step_groups: Vec<StepGroup>,
    /// Detector pixels across one pupil image.
    detector_pixels: usize,
    /// Flat detector indices `[4][d][d]` inside the pupil footprints.
    valid: Vec<usize>,
    /// Normalised flat-wavefront signal on the valid pixels.
    reference: Vec<f64>,
    /// The flat wavefront's detector total: the light a frame brings, against which a photon
    /// budget is counted.
    flat_total: f64,
    scratch: Mutex<Vec<Scratch>>,
}

impl std::fmt::Debug for ModulatedPyramid {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ModulatedPyramid")
            .field("spec", &self.spec)
            .field("pupil_pixels", &self.n)
            .field("fft_size", &self.m)
            .field("signals", &self.valid.len())
            .finish()
    }
}

impl ModulatedPyramid {
    /// The pyramid on `pupil`, with its flat-wavefront reference.
    pub fn new(pupil: &Pupil, spec: PyramidSpec) -> Result<Self> {
        let origin = "pyramid";
        let r = spec.modulation_radius_lambda_over_d;
        if !(r.is_finite() && r >= 0.0) {
            return Err(parameter_error(
                origin,
                "modulation_radius_lambda_over_d",
                r,
                "a radius >= 0",
            ));
        }
        if spec.modulation_steps == 0 {
            return Err(parameter_error(origin, "modulation_steps", 0, "at least 1"));
        }
        if !(2..=8).contains(&spec.focal_sampling) {
            return Err(parameter_error(origin, "focal_sampling", spec.focal_sampling, "2 to 8"));
        }
        let n = pupil.pixels();
        let b = spec.detector_binning;
        if b == 0 || n % b != 0 {
            return Err(parameter_error(
                origin,
                "detector_binning",
                b,
                &format!("a divisor of the {n} pupil pixels"),
            ));
        }
        let m = spec.focal_sampling * n;
        if m % 4 != 0 {
            return Err(parameter_error(
                origin,
                "focal_sampling",
                spec.focal_sampling,
                "q * pupil_pixels divisible by 4",
            ));
        }
        let mut planner = FftPlanner::<f32>::new();
        let fft = planner.plan_fft_forward(m);
        let ifft = planner.plan_fft_inverse(m);
        let half_pixel_tilt = (0..m)
            .map(|x| {
                let phase = -std::f64::consts::PI * x as f64 / m as f64;
                C32::new(phase.cos() as f32, phase.sin() as f32)
            })
            .collect();
        let q = spec.focal_sampling as f64;
        // Steps k and steps/2 - k (mod steps) share their y displacement.
        let mut groups: Vec<(f64, Vec<f64>)> = Vec::new();
        for k in 0..spec.modulation_steps {
            let theta = 2.0 * std::f64::consts::PI * k as f64 / spec.modulation_steps as f64;
            let (x, y) = (q * r * theta.cos(), q * r * theta.sin());
            match groups.iter_mut().find(|(g, _)| (g - y).abs() < 1e-9) {
                Some((_, xs)) => xs.push(x),
                None => groups.push((y, vec![x])),
            }
        }
        // A fixed order (single steps first): the detector image is summed over the groups in it.
        groups.sort_by_key(|(_, xs)| xs.len());
        let step_groups = groups
            .into_iter()
            .map(|(y, xs)| StepGroup {
                y: facet_phasors(m, y),
                x: xs.into_iter().map(|x| facet_phasors(m, x)).collect(),
            })
            .collect();
        let d = n / b;
        // A detector pixel is valid if any pupil pixel it bins is inside the aperture.
        let footprint: Vec<bool> = (0..d * d)
            .map(|p| {
                let (py, px) = (p / d, p % d);
                (0..b * b).any(|i| pupil.amplitude[(py * b + i / b) * n + px * b + i % b] > 0.0)
            })
            .collect();
        let valid = (0..4)
            .flat_map(|quadrant| (0..d * d).map(move |p| (quadrant, p)))
            .filter(|&(_, p)| footprint[p])
            .map(|(quadrant, p)| quadrant * d * d + p)
            .collect();
        let mut pyramid = Self {
            spec,
            n,
            m,
            fft,
            ifft,
            half_pixel_tilt,
            step_groups,
            detector_pixels: d,
            valid,
            reference: Vec::new(),
            flat_total: 0.0,
            scratch: Mutex::new(Vec::new()),
        };
        let flat: Vec<C64> = pupil.amplitude.iter().map(|&a| C64::new(a, 0.0)).collect();
        let flat_image = pyramid.detector_image(&flat);
        pyramid.flat_total = flat_image.iter().sum();
        pyramid.reference = pyramid.normalised(&flat_image);
        Ok(pyramid)
    }

    /// The parameters.
    pub fn spec(&self) -> &PyramidSpec {
        &self.spec
    }

    /// Number of signals (valid detector pixels).
    pub fn n_signals(&self) -> usize {
        self.valid.len()
    }

    /// The detector pixels the signal reads (flat indices of `[4, d, d]`, inside the pupil
    /// footprints), in the signal's order.
    pub fn valid_pixels(&self) -> &[usize] {
        &self.valid
    }

    /// Detector pixels across one pupil image.
    pub fn detector_pixels(&self) -> usize {
        self.detector_pixels
    }

    /// The detector image `[4, d, d]` (quadrants ordered `(y low, x low), (y low, x high),
    /// (y high, x low), (y high, x high)`), in units of the pupil power summed over the steps and
    /// divided by their number: with `q = 2` the four images hold all the light.
    pub fn detector_image(&self, pupil_field: &[C64]) -> Vec<f64> {
        let (n, m) = (self.n, self.m);
        assert_eq!(pupil_field.len(), n * n, "pyramid pupil field");
        let mut spectrum = vec![C32::default(); m * m];
        self.with_scratch(|scratch| self.focal_spectrum(pupil_field, scratch, &mut spectrum));
        let d = self.detector_pixels;
        // One task a step group, summed in the groups' order: the image does not depend on the
        // number of threads (a reduction tree shaped by the threads would round differently).
        let parts: Vec<Vec<f64>> = self
            .step_groups
            .par_iter()
            .map(|group| self.with_scratch(|scratch| self.modulate(&spectrum, std::slice::from_ref(group), scratch)))
            .collect();
        let mut image = vec![0.0; 4 * d * d];
        for part in parts {
            image.iter_mut().zip(part).for_each(|(x, y)| *x += y);
        }
        let scale = 1.0 / ((m as f64).powi(4) * self.spec.modulation_steps as f64);
        image.iter_mut().for_each(|v| *v *= scale);
        image
    }

    /// Runs `f` with a worker's buffers from the pool (made on first use).
    fn with_scratch<T>(&self, f: impl FnOnce(&mut Scratch) -> T) -> T {
        let taken = self.scratch.lock().expect("the scratch pool is never poisoned").pop();
        let m = self.m;
        let mut scratch = taken.unwrap_or_else(|| Scratch {
            work: vec![C32::default(); m * m],
            gathered: vec![C32::default(); 2 * self.n * m],
            fft: vec![
                C32::default();
                self.fft
                    .get_inplace_scratch_len()
                    .max(self.ifft.get_inplace_scratch_len())
            ],
            images: vec![0.0; 4 * self.n * self.n],
        });
        let result = f(&mut scratch);
        self.scratch
            .lock()
            .expect("the scratch pool is never poisoned")
            .push(scratch);
        result
    }

    /// The focal field, transposed (`[u_x][u_y]`), of the padded pupil field.
    fn focal_spectrum(&self, pupil_field: &[C64], scratch: &mut Scratch, spectrum: &mut [C32]) {
        let (n, m) = (self.n, self.m);
        let c0 = (m - n) / 2;
        let padded = &mut scratch.work;
        padded.fill(C32::default());
        for iy in 0..n {
            let row = &mut padded[(c0 + iy) * m..(c0 + iy + 1) * m];
            let ty = self.half_pixel_tilt[c0 + iy];
            for ix in 0..n {
                let e = pupil_field[iy * n + ix];
                row[c0 + ix] = C32::new(e.re as f32, e.im as f32) * ty * self.half_pixel_tilt[c0 + ix];
            }
        }
        self.forward_rows(&mut padded[c0 * m..(c0 + n) * m]);
        // The transpose, strips of the spectrum's rows in parallel.
        spectrum
            .par_chunks_mut(STRIP_ROWS * m)
            .enumerate()
            .for_each(|(strip, rows)| {
                let columns = rows.len() / m;
                transpose_block(&padded[strip * STRIP_ROWS..], m, rows, m, m, columns);
            });
        self.forward_rows(spectrum);
    }

    /// The forward transform of every `M`-long row of `rows`, strips of rows in parallel.
    fn forward_rows(&self, rows: &mut [C32]) {
        let scratch_len = self.fft.get_inplace_scratch_len();
        rows.par_chunks_mut(STRIP_ROWS * self.m).for_each_init(
            || vec![C32::default(); scratch_len],
            |scratch, strip| self.fft.process_with_scratch(strip, scratch),
        );
    }

    /// Detector image (unnormalised) of some groups of modulation steps.
    fn modulate(&self, spectrum: &[C32], groups: &[StepGroup], scratch: &mut Scratch) -> Vec<f64> {
        let m = self.m;
        let (n, b) = (self.n, self.spec.detector_binning);
        let [low, high] = window_starts(m, n);
        let Scratch {
            work,
            gathered,
            fft,
            images,
        } = scratch;
        images.fill(0.0);
        // The mask is separable: its y factor multiplies each row before the transform along y
        // (shared by the group), its x factor each gathered column before the transform along x.
        // Both passes run a strip of rows at a time through `work`, so that the strip stays in
        // the first-level cache from the product through the transform to the transpose or the
        // intensities; only `spectrum` and `gathered` stream through the second level.
        for group in groups {
            for u0 in (0..m).step_by(STRIP_ROWS) {
                let strip_rows = STRIP_ROWS.min(m - u0);
                let strip = &mut work[..strip_rows * m];
                multiply_rows(strip, &spectrum[u0 * m..(u0 + strip_rows) * m], &group.y);
                self.ifft.process_with_scratch(strip, fft);
                for (window, start) in [low, high].into_iter().enumerate() {
                    let columns = &mut gathered[window * n * m + u0..];
                    transpose_block(&strip[start..], m, columns, m, strip_rows, n);
                }
            }
            for mask_x in &group.x {
                for r0 in (0..2 * n).step_by(STRIP_ROWS) {
                    let strip_rows = STRIP_ROWS.min(2 * n - r0);
                    let strip = &mut work[..strip_rows * m];
                    multiply_rows(strip, &gathered[r0 * m..(r0 + strip_rows) * m], mask_x);
                    self.ifft.process_with_scratch(strip, fft);
                    accumulate_windows(strip, r0, m, n, [low, high], images);
                }
            }
        }
        // Bin onto the detector, in double precision.
        let d = self.detector_pixels;
        let mut detector = vec![0.0f64; 4 * d * d];
        for (r, row) in images.chunks_exact(n).enumerate() {
            // Row r is row r % n of image r / n: detector row (r / n) d + (r % n) / b.
            let out = &mut detector[(r / n * d + r % n / b) * d..][..d];
            for (pixel, block) in out.iter_mut().zip(row.chunks_exact(b)) {
                *pixel += block.iter().map(|&v| v as f64).sum::<f64>();
            }
        }
        detector
    }

    /// Valid pixels of a detector image divided by its total flux.
    fn normalised(&self, image: &[f64]) -> Vec<f64> {
        let total: f64 = image.iter().sum();
        let scale = if total > 0.0 { 1.0 / total } else { 0.0 };
        self.valid.iter().map(|&i| image[i] * scale).collect()
    }

    /// The sensor's signal for a pupil field: normalised valid pixels minus the flat reference.
    pub fn signal(&self, pupil_field: &[C64]) -> Vec<f64> {
        self.signal_of(&self.detector_image(pupil_field))
    }

    /// The signal read from photon counts: each detector pixel a Poisson count of mean `photons`
    /// times its share of the flat wavefront's detected light (`photons` counted a frame for an
    /// unaberrated pupil; at `q = 2` the four windows hold all the light, so these are the
    /// photons entering the pyramid), drawn from `rng` in pixel order, then normalised by the
    /// counted total as [`Self::signal`]. A frame that counts nothing carries no measurement and
    /// reads a zero signal (no correction), not the reference's negative.
    pub fn signal_with_photons(&self, pupil_field: &[C64], photons: f64, rng: &mut StdRng) -> Vec<f64> {
        let mut image = self.detector_image(pupil_field);
        image.iter_mut().for_each(|v| *v /= self.flat_total);
        draw_photon_counts(&mut image, photons, rng);
        if image.iter().all(|&v| v == 0.0) {
            return vec![0.0; self.valid.len()];
        }
        self.signal_of(&image)
    }

    /// Normalised valid pixels of `image` minus the flat reference.
    fn signal_of(&self, image: &[f64]) -> Vec<f64> {
        let mut s = self.normalised(image);
        s.iter_mut().zip(&self.reference).for_each(|(v, r)| *v -= r);
        s
    }
}
