//! Fraunhofer propagation from a pupil to the focal plane of a perfect lens (Goodman 2005,
//! eq. 5-14), and its adjoint.
//!
//! `E_f(u) = 1 / (i lambda f) * sum_x E_p(x) exp(-2 pi i x.u / (lambda f)) w_p`: pupil lengths in
//! metres, focal lengths in micrometres, and the focal field scaled so that power is conserved,
//! `sum |E_f|^2 w_f = sum |E_p|^2 w_p` over the whole focal plane, where `w` is each grid's pixel
//! area in its own unit. A separable matrix Fourier transform (MFT, Soummer et al. 2007) serves
//! any focal window; a zero-padded FFT takes over where it is exact (the focal pitch divides the
//! FFT's) and cheaper.

use std::sync::Arc;

use num_complex::Complex64 as C64;
use rustfft::{Fft, FftPlanner};

use crate::dense::{Conj, matmul_c64};
use crate::error::{ModelError, Result, require_positive};
use crate::grid::Grid;

const UM: f64 = 1e-6;

/// How a [`Fraunhofer`] propagator computes its transform.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FourierMethod {
    /// Separable matrix Fourier transform: any focal window.
    Mft,
    /// Zero-padded FFT of the given size, exact when the focal pitch is `lambda f / (n dx)`.
    Fft(usize),
}

/// A pupil-to-focal-plane propagator with its adjoint.
#[derive(Clone)]
pub struct Fraunhofer {
    pupil: Grid,
    focal: Grid,
    method: FourierMethod,
    /// Forward normalisation `w_p / (i lambda f)`, converted to fields per square micrometre.
    scale: C64,
    /// `lambda f` in square metres.
    lambda_f: f64,
    /// MFT kernels `exp(-2 pi i x u / (lambda f))`: `[focal.nx x pupil.nx]` and `[focal.ny x pupil.ny]`.
    kernel_x: Vec<C64>,
    kernel_y: Vec<C64>,
    fft: Option<FftPlan>,
}

#[derive(Clone)]
struct FftPlan {
    n: usize,
    forward: Arc<dyn Fft<f64>>,
    inverse: Arc<dyn Fft<f64>>,
}

impl std::fmt::Debug for Fraunhofer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Fraunhofer")
            .field("pupil", &self.pupil)
            .field("focal", &self.focal)
            .field("method", &self.method)
            .finish()
    }
}

impl Fraunhofer {
    /// Propagator from `pupil` (metres) to `focal` (micrometres) for a lens of focal length
    /// `focal_length_m` at `wavelength_m`; picks the cheaper exact method.
    pub fn new(pupil: &Grid, focal: &Grid, wavelength_m: f64, focal_length_m: f64) -> Result<Self> {
        let mut prop = Self::with_method(pupil, focal, wavelength_m, focal_length_m, FourierMethod::Mft)?;
        if let Some(n) = prop.exact_fft_size() {
            let mft_cost = (focal.ny * pupil.ny * pupil.nx + focal.ny * pupil.nx * focal.nx) as f64;
            let fft_cost = 2.0 * (n * n) as f64 * (n as f64).log2();
            if fft_cost < mft_cost {
                prop = Self::with_method(pupil, focal, wavelength_m, focal_length_m, FourierMethod::Fft(n))?;
            }
        }
        Ok(prop)
    }

    /// Propagator with a chosen method; `FourierMethod::Fft(n)` is refused unless exact.
    pub fn with_method(
        pupil: &Grid,
        focal: &Grid,
        wavelength_m: f64,
        focal_length_m: f64,
        method: FourierMethod,
    ) -> Result<Self> {
        require_positive("wavelength_m", wavelength_m)?;
        require_positive("focal_length_m", focal_length_m)?;
        require_positive("pupil pitch", pupil.delta)?;
        require_positive("focal pitch", focal.delta)?;
        let lambda_f = wavelength_m * focal_length_m;
        let kernel = |us_um: Vec<f64>, xs_m: Vec<f64>| -> Vec<C64> {
            let mut k = Vec::with_capacity(us_um.len() * xs_m.len());
            for u in &us_um {
                for x in &xs_m {
                    let phase = -2.0 * std::f64::consts::PI * x * u * UM / lambda_f;
                    k.push(C64::from_polar(1.0, phase));
                }
            }
            k
        };
        let mut prop = Self {
            pupil: pupil.clone(),
            focal: focal.clone(),
            method: FourierMethod::Mft,
            scale: C64::new(0.0, -pupil.weight() * UM / lambda_f),
            lambda_f,
            kernel_x: kernel(focal.xs(), pupil.xs()),
            kernel_y: kernel(focal.ys(), pupil.ys()),
            fft: None,
        };
        if let FourierMethod::Fft(n) = method {
            if prop.exact_fft_size() != Some(n) {
                return Err(ModelError::Physics(format!(
                    "an FFT of size {n} is not exact for this pupil and focal grid (exact size: {:?})",
                    prop.exact_fft_size()
                )));
            }
            let mut planner = FftPlanner::new();
            prop.fft = Some(FftPlan {
                n,
                forward: planner.plan_fft_forward(n),
                inverse: planner.plan_fft_inverse(n),
            });
            prop.method = method;
        }
        Ok(prop)
    }

    /// FFT size `n` for which the focal pitch is exactly `lambda f / (n dx)`, if there is one
    /// large enough to hold both grids.
    fn exact_fft_size(&self) -> Option<usize> {
        let lambda_f = self.lambda_f;
        let n = lambda_f / (self.pupil.delta * self.focal.delta * UM);
        let rounded = n.round();
        let big_enough = rounded as usize >= self.pupil.nx.max(self.pupil.ny).max(self.focal.nx).max(self.focal.ny);
        ((n - rounded).abs() < 1e-9 * n && big_enough).then_some(rounded as usize)
    }

    /// The pupil grid (metres).
    pub fn pupil(&self) -> &Grid {
        &self.pupil
    }

    /// The focal grid (micrometres).
    pub fn focal(&self) -> &Grid {
        &self.focal
    }

    /// The method in use.
    pub fn method(&self) -> FourierMethod {
        self.method
    }

    /// Focal field `[focal.ny x focal.nx]` of a pupil field `[pupil.ny x pupil.nx]`.
    pub fn forward(&self, pupil_field: &[C64]) -> Vec<C64> {
        assert_eq!(pupil_field.len(), self.pupil.len(), "pupil field length");
        match &self.fft {
            None => self.mft(pupil_field, false),
            Some(plan) => self.fft_transform(plan, pupil_field, false),
        }
    }

    /// Adjoint of [`Self::forward`] for the grids' weighted inner products
    /// `<a, b> = sum conj(a) b w`: `<forward(u), v>_focal = <u, adjoint(v)>_pupil`. On a focal
    /// window that holds all the light this is the inverse propagation.
    pub fn adjoint(&self, focal_field: &[C64]) -> Vec<C64> {
        assert_eq!(focal_field.len(), self.focal.len(), "focal field length");
        match &self.fft {
            None => self.mft(focal_field, true),
            Some(plan) => self.fft_transform(plan, focal_field, true),
        }
    }

    /// Separable MFT: `E_f = s K_y E_p K_x^T`, adjoint `E_p = (w_f / w_p) conj(s) K_y^H E_f conj(K_x)`.
    fn mft(&self, field: &[C64], adjoint: bool) -> Vec<C64> {
        let (p, f) = (&self.pupil, &self.focal);
        if !adjoint {
            let mut tmp = vec![C64::default(); f.ny * p.nx];
            matmul_c64(
                &mut tmp,
                &self.kernel_y,
                Conj::No,
                field,
                (f.ny, p.ny, p.nx),
                self.scale,
            );
            // (K_x tmp^T)^T = tmp K_x^T, computed as K_x * tmp^T then transposed.
            let tmp_t = transpose(&tmp, f.ny, p.nx);
            let mut out_t = vec![C64::default(); f.nx * f.ny];
            matmul_c64(
                &mut out_t,
                &self.kernel_x,
                Conj::No,
                &tmp_t,
                (f.nx, p.nx, f.ny),
                C64::new(1.0, 0.0),
            );
            transpose(&out_t, f.nx, f.ny)
        } else {
            let alpha = self.scale.conj() * (f.weight() / p.weight());
            let ky_h = conj_transpose(&self.kernel_y, f.ny, p.ny);
            let kx_h = conj_transpose(&self.kernel_x, f.nx, p.nx);
            let mut tmp = vec![C64::default(); p.ny * f.nx];
            matmul_c64(&mut tmp, &ky_h, Conj::No, field, (p.ny, f.ny, f.nx), alpha);
            let tmp_t = transpose(&tmp, p.ny, f.nx);
            let mut out_t = vec![C64::default(); p.nx * p.ny];
            matmul_c64(
                &mut out_t,
                &kx_h,
                Conj::No,
                &tmp_t,
                (p.nx, f.nx, p.ny),
                C64::new(1.0, 0.0),
            );
            transpose(&out_t, p.nx, p.ny)
        }
    }

    /// FFT path. With `x_j = x0 + j dx`, `u_k = u0 + k du` and `dx du = lambda f / n`:
    /// `exp(-2 pi i x_j u_k / lambda f) = exp(-2 pi i x0 u_k / lambda f) exp(-2 pi i j dx u0 / lambda f) exp(-2 pi i j k / n)`,
    /// so linear phase ramps before and after a plain DFT give the exact transform.
    fn fft_transform(&self, plan: &FftPlan, field: &[C64], adjoint: bool) -> Vec<C64> {
        let (p, f) = (&self.pupil, &self.focal);
        let lambda_f = self.lambda_f;
        let two_pi = 2.0 * std::f64::consts::PI;
        let ramp = |offset: f64, coords: Vec<f64>, sign: f64| -> Vec<C64> {
            coords
                .iter()
                .map(|c| C64::from_polar(1.0, sign * two_pi * offset * c / lambda_f))
                .collect()
        };
        // Pupil-side ramps use focal offsets and vice versa (coordinates in metres).
        let px: Vec<f64> = (0..p.nx).map(|j| j as f64 * p.delta).collect();
        let py: Vec<f64> = (0..p.ny).map(|j| j as f64 * p.delta).collect();
        let fx: Vec<f64> = f.xs().iter().map(|u| u * UM).collect();
        let fy: Vec<f64> = f.ys().iter().map(|u| u * UM).collect();
        let n = plan.n;
        let sign = if adjoint { 1.0 } else { -1.0 };
        let pre_x = ramp(f.x0 * UM, px, sign);
        let pre_y = ramp(f.y0 * UM, py, sign);
        let post_x = ramp(p.x0, fx, sign);
        let post_y = ramp(p.y0, fy, sign);
        let fft = if adjoint { &plan.inverse } else { &plan.forward };
        let mut buf = vec![C64::default(); n * n];
        if !adjoint {
            for iy in 0..p.ny {
                for ix in 0..p.nx {
                    buf[iy * n + ix] = field[iy * p.nx + ix] * pre_x[ix] * pre_y[iy];
                }
            }
        } else {
            for iy in 0..f.ny {
                for ix in 0..f.nx {
                    buf[iy * n + ix] = field[iy * f.nx + ix] * post_x[ix] * post_y[iy];
                }
            }
        }
        fft_2d(fft.as_ref(), &mut buf, n);
        if !adjoint {
            let mut out = vec![C64::default(); f.len()];
            for iy in 0..f.ny {
                for ix in 0..f.nx {
                    out[iy * f.nx + ix] = buf[iy * n + ix] * post_x[ix] * post_y[iy] * self.scale;
                }
            }
            out
        } else {
            let alpha = self.scale.conj() * (f.weight() / p.weight());
            let mut out = vec![C64::default(); p.len()];
            for iy in 0..p.ny {
                for ix in 0..p.nx {
                    out[iy * p.nx + ix] = buf[iy * n + ix] * pre_x[ix] * pre_y[iy] * alpha;
                }
            }
            out
        }
    }
}

/// In-place 2-D transform of an `n x n` row-major buffer.
fn fft_2d(fft: &dyn Fft<f64>, buf: &mut [C64], n: usize) {
    for row in buf.chunks_exact_mut(n) {
        fft.process(row);
    }
    let mut t = transpose(buf, n, n);
    for row in t.chunks_exact_mut(n) {
        fft.process(row);
    }
    buf.copy_from_slice(&transpose(&t, n, n));
}

fn transpose(a: &[C64], rows: usize, cols: usize) -> Vec<C64> {
    let mut t = vec![C64::default(); a.len()];
    for r in 0..rows {
        for c in 0..cols {
            t[c * rows + r] = a[r * cols + c];
        }
    }
    t
}

fn conj_transpose(a: &[C64], rows: usize, cols: usize) -> Vec<C64> {
    transpose(a, rows, cols).into_iter().map(|z| z.conj()).collect()
}
