//! The photonic lantern as the loop's second wavefront sensor.
//!
//! The lantern's collapsed model (design.md: `y = |T (a exp(i phi))|^2` on its own `P x P`
//! pupil) is driven by the loop's pupil field binned `b x b` onto the model's grid (the mean
//! complex field of each block: the model only resolves low orders). Its reconstructor returns
//! the model's modal coefficients; [`LanternWfs::to_dm`] maps them onto the DM's Zernike modes
//! by least squares on the model's pupil, so a fitted or BPM model with any mode set drives the
//! same mirror.
//!
//! The reconstructors read the ports scaled to the unaberrated model's total flux
//! ([`LanternWfs::signal`]). Behind the pyramid the residual's high orders scatter light beyond the
//! lantern's few guided modes: that lowers every port by about the same factor (a quarter at the
//! paper's D/r0 = 64), a drop that no sensed-mode aberration of the model makes, and which every
//! reconstructor would otherwise read as 0.1 to 0.2 rad of static low-order aberration for the loop
//! to write onto the DM. A real lantern divides by its total flux for the same reason (and for the
//! star's brightness). The sensed modes change the total flux too (second order in their
//! amplitude): the loop's reconstructors compare the signal with the model scaled to the same
//! total flux (`lantern_model::port_flux`), so that change is left out of both sides alike
//! instead of read as a bias.

use lantern_model::dense::{Regularisation, regularised_pseudo_inverse};
use lantern_model::gradient_retrieval::{GradientRetrieval, GradientSettings};
use lantern_model::port_flux::{match_jacobian_to_flux, scale_to_flux};
use lantern_model::shot_noise::draw_photon_counts;
use lantern_model::zernike::ZernikeBasis;
use lantern_model::{Grid, LanternModel, PortFlux};
use num_complex::Complex64 as C64;
use rand::SeedableRng;
use rand::rngs::StdRng;

use crate::closed_loop::rms_difference;
use crate::error::{LoopError, Result};
use crate::modal_dm::{FIRST_NOLL, ModalDm};
use crate::pupil::Pupil;

/// The largest mean difference between the loop's binned aperture and the model's pupil.
const PUPIL_TOLERANCE: f64 = 0.05;

/// Levenberg-Marquardt steps of [`LanternWfs::fit_from`].
const FIT_ITERATIONS: usize = 20;

/// The lantern's optics on the loop's pupil.
#[derive(Debug, Clone)]
pub struct LanternWfs {
    model: LanternModel,
    binning: usize,
    /// Flat model-pupil indices with non-zero amplitude.
    active: Vec<usize>,
    /// `[N x A]`, the pupil-to-ports operator on those pixels.
    to_ports_active: Vec<C64>,
    /// `[K x M]`: DM commands of each of the model's modes.
    to_dm: Vec<f64>,
    /// Photons per frame entering the lantern's focal plane and the seed of their draws; `None`:
    /// noise-free intensities (the paper's loop).
    photon_noise: Option<(f64, u64)>,
    /// The unaberrated model's total port flux, to which [`Self::signal`] scales the ports.
    flat_flux: f64,
    /// Whether [`Self::signal`] scales the ports (false: the raw intensities, the paper's loop).
    normalise_flux: bool,
}

impl LanternWfs {
    /// Puts `model` behind the loop's `pupil`; refused if the loop's sampling is not a whole
    /// multiple of the model's or if the two pupils differ.
    pub fn new(model: LanternModel, pupil: &Pupil, dm: &ModalDm) -> Result<Self> {
        let origin = "lantern wfs";
        let (n, p) = (pupil.pixels(), model.pupil_pixels());
        if n % p != 0 {
            return Err(LoopError::Mismatch {
                origin: origin.into(),
                message: format!(
                    "the loop's pupil has {n} pixels, not a whole multiple of the lantern model's {p}: set telescope.pupil_pixels to {}",
                    p * (n / p).max(1)
                ),
            });
        }
        let binning = n / p;
        let binned = bin(
            &pupil.amplitude.iter().map(|&a| C64::new(a, 0.0)).collect::<Vec<_>>(),
            n,
            binning,
        );
        let amplitude = model.pupil_amplitude();
        let (peak, total) = (
            amplitude.iter().copied().fold(0.0, f64::max),
            amplitude.iter().sum::<f64>(),
        );
        let difference: f64 = binned
            .iter()
            .zip(amplitude)
            .map(|(b, &a)| (b.re - a / peak).abs())
            .sum();
        if !(peak > 0.0 && difference * peak / total <= PUPIL_TOLERANCE) {
            return Err(LoopError::Mismatch {
                origin: origin.into(),
                message: format!(
                    "the lantern model's pupil differs from the loop's circular aperture (mean difference {:.3}); build the model for the same unobstructed pupil",
                    difference * peak / total
                ),
            });
        }
        let active: Vec<usize> = (0..p * p).filter(|&i| amplitude[i] > 0.0).collect();
        let to_ports_active = ports_on_active(&model, &active);
        let to_dm = mode_map(&model, &active, pupil.spec.diameter_m, dm)?;
        Ok(Self {
            binning,
            active,
            to_ports_active,
            to_dm,
            photon_noise: None,
            flat_flux: model.intensities(&vec![0.0; model.n_modes()]).iter().sum(),
            normalise_flux: true,
            model,
        })
    }

    /// Whether the reconstructors read the ports scaled to the unaberrated model's total flux
    /// (the default) or the raw intensities (the paper's loop).
    pub fn with_flux_normalisation(mut self, normalised: bool) -> Self {
        self.normalise_flux = normalised;
        self
    }

    /// The `measured` ports' total flux over the unaberrated model's.
    pub fn coupled_fraction(&self, measured: &[f64]) -> f64 {
        measured.iter().sum::<f64>() / self.flat_flux
    }

    /// What the reconstructors read: the `measured` ports scaled to the unaberrated model's total
    /// flux (module doc), or as measured without flux normalisation.
    pub fn signal(&self, measured: &[f64]) -> Vec<f64> {
        let mut signal = measured.to_vec();
        if self.normalise_flux {
            scale_to_flux(&mut signal, self.flat_flux);
        }
        signal
    }

    /// Port counts drawn from Poisson laws of mean `photons x intensity` each frame (from `seed`),
    /// read back as fractions of `photons`.
    pub fn with_photon_noise(mut self, photons: f64, seed: u64) -> Result<Self> {
        crate::error::require_positive("lantern", "photons", photons, "photons per frame > 0")?;
        self.photon_noise = Some((photons, seed));
        Ok(self)
    }

    /// Photons a frame into the lantern's focal plane (`None`: noise free).
    pub fn photons(&self) -> Option<f64> {
        self.photon_noise.map(|(photons, _)| photons)
    }

    /// A fresh generator of the photon draws (the same stream for every run, so configurations
    /// compare on the same noise); `None` when noise free.
    pub fn noise_generator(&self) -> Option<StdRng> {
        self.photon_noise.map(|(_, seed)| StdRng::seed_from_u64(seed))
    }

    /// How far the model at `coefficients` is from the `measured` port intensities `y`, beyond
    /// their photon noise: `sqrt(max(0, |I - y|^2 - E) / |y|^2)`, with `I` the modelled
    /// intensities (scaled to the measured total flux when the signal is flux-normalised, as the
    /// reconstructors then compare them) and `E` the photon noise that a least-squares fit leaves
    /// ([`Self::noise_residual`]; 0 when noise free). Infinite for a frame without light, which
    /// nothing explains, and for a non-finite reading.
    pub fn misfit(&self, coefficients: &[f64], measured: &[f64]) -> f64 {
        let measured_flux: f64 = measured.iter().sum();
        if !(measured_flux.is_finite() && measured_flux > 0.0) {
            return f64::INFINITY;
        }
        let m = self.model.n_modes();
        let (mut modelled, mut jacobian) = match self.photon_noise {
            Some(_) => {
                let (y, j) = self.model.jacobian(coefficients);
                (y, Some(j))
            }
            None => (self.model.intensities(coefficients), None),
        };
        if self.normalise_flux {
            match jacobian.as_mut() {
                Some(j) => match_jacobian_to_flux(&mut modelled, j, m, measured_flux),
                None => scale_to_flux(&mut modelled, measured_flux),
            }
        }
        let (gap, norm) = modelled
            .iter()
            .zip(measured)
            .fold((0.0, 0.0), |(g, n), (i, y)| (g + (i - y) * (i - y), n + y * y));
        let noise = self
            .photon_noise
            .zip(jacobian)
            .map_or(0.0, |((photons, _), j)| self.noise_residual(&modelled, &j, photons));
        let misfit = ((gap - noise).max(0.0) / norm.max(f64::MIN_POSITIVE)).sqrt();
        // A NaN (a non-finite reading or noise term) would pass `max(0)` as a perfect fit.
        if gap.is_finite() && noise.is_finite() {
            misfit
        } else {
            f64::INFINITY
        }
    }

    /// The model's coefficients that best explain the `measured` ports near `start`: a few
    /// Levenberg-Marquardt steps (`lantern_model::gradient_retrieval`, flux-matched when the
    /// signal is normalised) from `start`, no extra starts.
    pub fn fit_from(&self, start: &[f64], measured: &[f64]) -> Vec<f64> {
        let settings = GradientSettings {
            max_iterations: FIT_ITERATIONS,
            extra_starts: 0,
            flux: if self.normalise_flux {
                PortFlux::Matched
            } else {
                PortFlux::Absolute
            },
            ..GradientSettings::default()
        };
        GradientRetrieval::new(&self.model, settings, None)
            .solve_from(start, measured, &vec![1.0; measured.len()])
            .0
    }

    /// The misfit guard's verdict on the lantern's reading `estimate` of the `measured` ports
    /// (whose [`Self::misfit`] is `misfit`), against the pyramid's reading `pyramid_sensed` of the
    /// sensed DM modes ([`Self::sensed_dm_modes`]). The reading stands when the model at it
    /// explains the ports (`misfit <= misfit_max`); or, for a reconstructor beyond its linear
    /// range (a large NCPA, which the pyramid cannot see), when the model explains them at a fit
    /// started from the reading ([`Self::fit_from`]), the reading is within `range_rad` of that
    /// fit (RMS over the sensed modes), and nearer it than the pyramid's reading is.
    pub fn reading_stands(
        &self,
        estimate: &[f64],
        misfit: f64,
        measured: &[f64],
        pyramid_sensed: &[f64],
        misfit_max: f64,
        range_rad: f64,
    ) -> bool {
        if misfit <= misfit_max {
            return true;
        }
        let sensed = self.sensed_dm_modes();
        let on_sensed = |coefficients: &[f64]| -> Vec<f64> {
            let dm = self.to_dm(coefficients);
            sensed.iter().map(|&j| dm[j]).collect()
        };
        let fit = self.fit_from(estimate, measured);
        let (fit_sensed, lantern_sensed) = (on_sensed(&fit), on_sensed(estimate));
        let lantern_distance = rms_difference(&fit_sensed, &lantern_sensed);
        self.misfit(&fit, measured) <= misfit_max
            && lantern_distance <= range_rad
            && lantern_distance < rms_difference(&fit_sensed, pyramid_sensed)
    }

    /// The expected energy `E |r|^2` of the residual that a least-squares fit of the model's
    /// modes leaves of Poisson noise over `photons` (variance `I_n / N_ph` a port), to first
    /// order, at the modelled intensities `I` with Jacobian `j` `[N x M]` (flux-matched ones
    /// when the signal is normalised): `sum_n (1 - P_nn) I_n / N_ph`, with `P = J J^+` the fit's
    /// hat matrix; flux-matched, the scale is fixed by the measured total, which takes
    /// `I^T (1 - P) I / (S N_ph)` more (`S = sum_n I_n`; the counts' covariance about their own
    /// total is `(diag(I) - I I^T / S) / N_ph`). NaN if `J` has no singular value
    /// decomposition, which only non-finite intensities cause.
    pub fn noise_residual(&self, modelled: &[f64], j: &[f64], photons: f64) -> f64 {
        let (n, m) = (modelled.len(), self.model.n_modes());
        let Ok(inverse) = regularised_pseudo_inverse(j, n, m, Regularisation::Cutoff { fraction: 1e-9 }) else {
            return f64::NAN;
        };
        // P applied to a port vector v: J (J^+ v).
        let project = |v: &[f64]| -> Vec<f64> {
            let coefficients: Vec<f64> = inverse
                .matrix
                .chunks_exact(n)
                .map(|row| row.iter().zip(v).map(|(a, b)| a * b).sum())
                .collect();
            j.chunks_exact(m)
                .map(|row| row.iter().zip(&coefficients).map(|(a, b)| a * b).sum())
                .collect()
        };
        let leverage = |i: usize| (0..m).map(|k| j[i * m + k] * inverse.matrix[k * n + i]).sum::<f64>();
        let kept: f64 = (0..n).map(|i| (1.0 - leverage(i)) * modelled[i].max(0.0)).sum();
        let scale_taken = if self.normalise_flux {
            let total: f64 = modelled.iter().sum();
            let projected = project(modelled);
            modelled.iter().zip(&projected).map(|(i, p)| i * (i - p)).sum::<f64>() / total
        } else {
            0.0
        };
        (kept - scale_taken) / photons
    }

    /// Port intensities as measured: noise free, or photon counts over the photon number.
    pub fn measure(&self, pupil_field: &[C64], generator: Option<&mut StdRng>) -> Vec<f64> {
        let mut y = self.intensities(pupil_field);
        if let (Some((photons, _)), Some(rng)) = (self.photon_noise, generator) {
            draw_photon_counts(&mut y, photons, rng);
        }
        y
    }

    /// Measures the ports through `truth` instead of the model: the lantern on the bench, or the
    /// beam-propagated one, while the reconstructors, the misfit and the flux normalisation keep
    /// the model (a fitted or idealised one). No inverse crime: the loop is then tested on ports
    /// its model did not make. Refused unless `truth` has the model's ports and pupil.
    pub fn with_truth(mut self, truth: &LanternModel) -> Result<Self> {
        let p = self.model.pupil_pixels();
        let same_pupil = truth.pupil_pixels() == p
            && truth
                .pupil_amplitude()
                .iter()
                .zip(self.model.pupil_amplitude())
                .all(|(a, b)| (*a > 0.0) == (*b > 0.0));
        if truth.n_ports() != self.model.n_ports() || !same_pupil {
            return Err(LoopError::Mismatch {
                origin: "lantern wfs".into(),
                message: format!(
                    "the truth lantern has {} ports on a {}-pixel pupil, the model {} on {}: they must have the same ports and aperture",
                    truth.n_ports(),
                    truth.pupil_pixels(),
                    self.model.n_ports(),
                    p
                ),
            });
        }
        self.to_ports_active = ports_on_active(truth, &self.active);
        Ok(self)
    }

    /// The lantern model.
    pub fn model(&self) -> &LanternModel {
        &self.model
    }

    /// Port intensities of a loop pupil field.
    pub fn intensities(&self, pupil_field: &[C64]) -> Vec<f64> {
        let p = self.model.pupil_pixels();
        let field = bin(pupil_field, p * self.binning, self.binning);
        let on_active: Vec<C64> = self.active.iter().map(|&i| field[i]).collect();
        self.to_ports_active
            .chunks_exact(on_active.len())
            .map(|row| row.iter().zip(&on_active).map(|(t, u)| t * u).sum::<C64>().norm_sqr())
            .collect()
    }

    /// DM commands `[K]` of the model's coefficients `[M]`.
    pub fn to_dm(&self, coefficients: &[f64]) -> Vec<f64> {
        let m = self.model.n_modes();
        assert_eq!(coefficients.len(), m, "lantern coefficients");
        self.to_dm
            .chunks_exact(m)
            .map(|row| row.iter().zip(coefficients).map(|(t, c)| t * c).sum())
            .collect()
    }

    /// DM modes that the lantern's modes touch (a row of `to_dm` above 1e-3 in magnitude).
    pub fn sensed_dm_modes(&self) -> Vec<usize> {
        let m = self.model.n_modes();
        (0..self.to_dm.len() / m)
            .filter(|&k| self.to_dm[k * m..(k + 1) * m].iter().any(|v| v.abs() > 1e-3))
            .collect()
    }
}

/// `[N x A]`: `model`'s pupil-to-ports operator on the `active` pixels of its pupil, for a field
/// of unit amplitude there (the operator times the pupil's peak amplitude).
fn ports_on_active(model: &LanternModel, active: &[usize]) -> Vec<C64> {
    let pixels = model.pupil_pixels() * model.pupil_pixels();
    let peak = model.pupil_amplitude().iter().copied().fold(0.0, f64::max);
    let to_ports = model.to_ports();
    to_ports
        .chunks_exact(pixels)
        .flat_map(|row| active.iter().map(move |&i| row[i] * peak))
        .collect()
}

/// Mean of each `b x b` block of an `n x n` field.
fn bin(field: &[C64], n: usize, b: usize) -> Vec<C64> {
    if b == 1 {
        return field.to_vec();
    }
    let p = n / b;
    let mut out = vec![C64::default(); p * p];
    for (y, row) in field.chunks_exact(n).enumerate() {
        let target = &mut out[(y / b) * p..(y / b + 1) * p];
        for (x, v) in row.iter().enumerate() {
            target[x / b] += v;
        }
    }
    let scale = 1.0 / (b * b) as f64;
    out.iter_mut().for_each(|v| *v *= scale);
    out
}

/// Least-squares DM commands of each model mode on the model's pupil: `pinv(Z_dm) Z_model`.
fn mode_map(model: &LanternModel, active: &[usize], diameter_m: f64, dm: &ModalDm) -> Result<Vec<f64>> {
    let (p, m, k) = (model.pupil_pixels(), model.n_modes(), dm.n_modes());
    let grid = Grid::cell_centred(p, diameter_m);
    let zernikes = ZernikeBasis::noll_range(&grid, diameter_m, FIRST_NOLL, k)?;
    let a = active.len();
    let design: Vec<f64> = active
        .iter()
        .flat_map(|&i| (0..k).map(move |j| (i, j)))
        .map(|(i, j)| zernikes.mode(j)[i])
        .collect();
    let inverse = regularised_pseudo_inverse(&design, a, k, Regularisation::Cutoff { fraction: 1e-6 })?;
    let modes = model.modes();
    let mut map = vec![0.0; k * m];
    for j in 0..k {
        for mode in 0..m {
            map[j * m + mode] = active
                .iter()
                .enumerate()
                .map(|(r, &i)| inverse.matrix[j * a + r] * modes[mode * p * p + i])
                .sum();
        }
    }
    Ok(map)
}
