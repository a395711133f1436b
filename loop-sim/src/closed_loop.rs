//! The single-conjugate AO loop of the paper (section 5): frozen-flow turbulence, one modal DM,
//! a modulated pyramid on the common path and the photonic lantern behind a static NCPA that
//! only it sees, at `f_loop` with one frame of delay.
//!
//! Each frame: the residual `phi = phi_turbulence - phi_DM` reaches the pyramid, and
//! `phi + phi_NCPA` the lantern and the science camera (the PSF at the lantern's entrance).
//! The pyramid's reconstruction `p` covers every DM mode. In the single-WFS configuration the
//! residual estimate is `e = p`. In a multi-WFS configuration, from `lantern_start_frame` on, the
//! modes the lantern senses get `e = H(p) + L(l)` (the paper's complementary filters on the
//! pyramid's and the lantern's reconstructions, `l` in DM modes); the others keep `e = p`. The
//! leaky integrator turns `e` into the next frame's commands.
//!
//! Since `H + L` is the identity, the lantern's contribution is `L(l - p)`: the low-passed
//! disagreement of the two sensors, which is the NCPA where the lantern reads right. Where it
//! reads wrong (a residual beyond its reconstructor's range) that disagreement integrates into a
//! low-order DM shape that pushes the lantern further out of range: the runaway that makes the
//! paper's multi-WFS loop lose to the pyramid alone at high D/r0. The range guard breaks it: a
//! frame whose `|l - p|` (RMS over the sensed modes) exceeds `lantern_range_rad` feeds `l = p` to
//! the low pass (the lantern is ignored for that frame), so the lantern's authority over the DM is
//! bounded by its range. A second guard asks the lantern model itself: a frame whose port
//! intensities the model at the reconstructed `l` misses by more than `lantern_misfit_max` (beyond
//! the photon noise) ignores the lantern too, unless a fit of the model started from `l` explains
//! them and lies within `lantern_range_rad` of `l` and nearer `l` than `p` (a reconstructor beyond
//! its linear range, on a large NCPA: its reading is the better one); it catches the estimates that stay near the pyramid's yet are
//! biased by a residual the lantern's few modes cannot describe. A third, the
//! flux guard ([`FluxGuard`]), ignores the lantern for good once the flux it couples falls below
//! the pyramid's own: it catches a bias that the model explains too well to be seen.
//! `lantern_gain` `g` scales the path, `e = p + g (H(p) + L(l) - p)`. The pyramid reads the DM's
//! correction of the NCPA, a static residual to it, with cross-talk into the modes only it senses;
//! those modes' error subtracts that reading, refreshed every `pyramid_reference_frames` frames
//! ([`PyramidReference`]), as a real pyramid is given reference slopes. The reconstructors read the
//! ports normalised to the model's unaberrated flux ([`LanternWfs::signal`]): without it the
//! residual's halo, which lowers every port alike, biases every reconstructor, and the guards can
//! only switch the lantern off. Each reconstructor then compares them with the model scaled alike
//! (flux-matched, `lantern_model::port_flux`), so the sensed modes' own change of the total flux
//! is no bias either.
//!
//! Photon noise: the lantern's ports count its photons ([`LanternWfs::with_photon_noise`]); with
//! a budget shared between the sensors ([`AoSystem::with_photon_budget`]) the pyramid's detector
//! counts the rest, or all of it when the pyramid closes the loop alone.

use std::time::Instant;

use lantern_model::Reconstructor;
use num_complex::Complex64 as C64;
use rand::SeedableRng;
use rand::rngs::StdRng;
use serde::{Deserialize, Serialize};

use crate::error::{Result, parameter_error, require_positive};
use crate::flux_guard::{FLUX_WINDOW_FRAMES, FluxGuard};
use crate::integrator::LeakyIntegrator;
use crate::lantern_wfs::LanternWfs;
use crate::modal_dm::ModalDm;
use crate::photon_budget::PhotonBudget;
use crate::pupil::Pupil;
use crate::pyramid::ModulatedPyramid;
use crate::pyramid_calibration::PyramidReconstructor;
use crate::pyramid_reference::PyramidReference;
use crate::science::strehl_on_axis;
use crate::temporal_filter::{Band, TemporalFilter, filter_alpha};
use crate::turbulence::InfinitePhaseScreen;

/// Controller parameters (the paper's: 800 Hz, gain 0.3, leak 0.999, 30 Hz, lantern from frame
/// 100).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ControlSpec {
    pub loop_rate_hz: f64,
    pub gain: f64,
    pub leak: f64,
    pub cutoff_hz: f64,
    pub lantern_start_frame: usize,
    pub frames: usize,
    /// Weight `g` of the lantern path (1: the paper's split).
    pub lantern_gain: f64,
    /// Frames where the lantern and the pyramid disagree by more than this RMS over the sensed
    /// modes (radians) ignore the lantern (infinite: the paper's loop, no guard).
    pub lantern_range_rad: f64,
    /// Frames where the lantern model at the reconstructed coefficients misses the measured port
    /// intensities by more than this fraction beyond their photon noise
    /// ([`LanternWfs::misfit`]) ignore the lantern, unless the model fitted from the lantern's
    /// reading explains the ports within it and lies within `lantern_range_rad` (RMS over the
    /// sensed modes) of that reading and nearer it than the pyramid's reading (infinite: no such
    /// guard).
    pub lantern_misfit_max: f64,
    /// The lantern is ignored for the rest of the run once its coupled flux, averaged over
    /// [`FLUX_WINDOW_FRAMES`] frames, falls this fraction below the pyramid's own before the
    /// lantern loop closed ([`FluxGuard`]; infinite: no such guard).
    pub lantern_flux_drop_max: f64,
    /// Frames between refreshes of the pyramid's reference for the lantern path's offset
    /// ([`PyramidReference`]; 0: none, the paper's complementary filters alone).
    pub pyramid_reference_frames: usize,
    /// The DM's tip command at the first frame (radians; 0: a flat mirror). A tiny value (1e-6)
    /// measures the loop's sensitivity to its state: where the loop is linear the change fades;
    /// beyond the pyramid's range (high D/r0) the loop amplifies it, and how far the run ends from
    /// the unperturbed one on the same turbulence is how much of a difference between two
    /// configurations on one realisation is that sensitivity, not either sensor.
    pub initial_tip_rad: f64,
}

impl Default for ControlSpec {
    fn default() -> Self {
        Self {
            loop_rate_hz: 800.0,
            gain: 0.3,
            leak: 0.999,
            cutoff_hz: 30.0,
            lantern_start_frame: 100,
            frames: 1000,
            lantern_gain: 1.0,
            lantern_range_rad: 0.6,
            lantern_misfit_max: 0.25,
            lantern_flux_drop_max: 0.05,
            pyramid_reference_frames: 10,
            initial_tip_rad: 0.0,
        }
    }
}

impl ControlSpec {
    /// Checks every parameter's range.
    pub fn validated(self) -> Result<Self> {
        let origin = "control";
        require_positive(origin, "loop_rate_hz", self.loop_rate_hz, "a positive number")?;
        require_positive(origin, "cutoff_hz", self.cutoff_hz, "a positive number")?;
        if !(self.gain.is_finite() && self.gain > 0.0 && self.gain <= 1.0) {
            return Err(parameter_error(origin, "gain", self.gain, "in (0, 1]"));
        }
        if !(self.leak.is_finite() && self.leak > 0.0 && self.leak <= 1.0) {
            return Err(parameter_error(origin, "leak", self.leak, "in (0, 1]"));
        }
        if !(self.lantern_gain.is_finite() && (0.0..=1.0).contains(&self.lantern_gain)) {
            return Err(parameter_error(origin, "lantern_gain", self.lantern_gain, "in [0, 1]"));
        }
        // The guards: positive, or infinite for none.
        for (name, value, expected) in [
            ("lantern_range_rad", self.lantern_range_rad, "> 0 rad (inf: no guard)"),
            ("lantern_misfit_max", self.lantern_misfit_max, "> 0 (inf: no guard)"),
            (
                "lantern_flux_drop_max",
                self.lantern_flux_drop_max,
                "> 0 (inf: no guard)",
            ),
        ] {
            if value.is_nan() || value <= 0.0 {
                return Err(parameter_error(origin, name, value, expected));
            }
        }
        if !self.initial_tip_rad.is_finite() {
            return Err(parameter_error(
                origin,
                "initial_tip_rad",
                self.initial_tip_rad,
                "a finite number of radians",
            ));
        }
        if self.frames == 0 {
            return Err(parameter_error(origin, "frames", 0, "at least 1"));
        }
        Ok(self)
    }
}

/// The optics and the pyramid's reconstructor, shared by every configuration.
pub struct AoSystem {
    pub pupil: Pupil,
    pub dm: ModalDm,
    pub pyramid: ModulatedPyramid,
    pub pyramid_reconstructor: PyramidReconstructor,
    pub lantern: LanternWfs,
    /// The static NCPA (radians) on the pupil grid, seen by the lantern and the science camera.
    pub ncpa: Vec<f64>,
    /// The pyramid through which [`PyramidReference`] reads the lantern path's DM shape: `None`,
    /// the sensing pyramid itself; another, a model of it that is not exact
    /// ([`AoSystem::with_reference_pyramid`]).
    pub reference_pyramid: Option<ModulatedPyramid>,
    /// Photon noise on the pyramid's detector from a budget shared with the lantern, and the
    /// seed of its draws ([`AoSystem::with_photon_budget`]); `None`: the pyramid noise free.
    pub pyramid_photons: Option<(PhotonBudget, u64)>,
}

/// Which sensors close the loop.
#[derive(Clone, Copy)]
pub enum Configuration<'a> {
    /// The pyramid alone, unfiltered.
    Single,
    /// The pyramid and the lantern with this reconstructor, split by the temporal filters.
    Multi(&'a dyn Reconstructor),
}

impl Configuration<'_> {
    /// `single` or the reconstructor's name.
    pub fn name(&self) -> &str {
        match self {
            Configuration::Single => "single",
            Configuration::Multi(r) => r.name(),
        }
    }
}

/// One frame of a run as [`AoSystem::run_observed`] shows it.
pub struct FrameView<'a> {
    pub frame: usize,
    /// The pupil field at the lantern's entrance and the science camera (the NCPA included).
    pub lantern_field: &'a [C64],
    /// The pyramid's reconstruction of the residual (which does not hold the NCPA), in DM
    /// commands (radians), before the lantern path's offset and the pyramid's reference enter.
    pub pyramid_reading: &'a [f64],
}

/// Wall time spent in each stage of a run, in seconds.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct StageTimes {
    pub turbulence: f64,
    pub dm: f64,
    /// The pyramid's optics and detector, to its signal.
    pub pyramid: f64,
    /// The lantern's ports from the field at its entrance.
    pub lantern: f64,
    /// The real-time path: both reconstructions, the guards, the filters and the integrator.
    pub reconstruction: f64,
    /// The field at the lantern's entrance and the science camera (the NCPA added) and its Strehl.
    pub strehl: f64,
}

impl StageTimes {
    /// Adds another run's times, stage by stage.
    pub fn add(&mut self, other: &StageTimes) {
        self.turbulence += other.turbulence;
        self.dm += other.dm;
        self.pyramid += other.pyramid;
        self.lantern += other.lantern;
        self.reconstruction += other.reconstruction;
        self.strehl += other.strehl;
    }

    /// Every stage multiplied by `k`.
    pub fn scaled(mut self, k: f64) -> StageTimes {
        for t in [
            &mut self.turbulence,
            &mut self.dm,
            &mut self.pyramid,
            &mut self.lantern,
            &mut self.reconstruction,
            &mut self.strehl,
        ] {
            *t *= k;
        }
        self
    }

    /// Sum over stages.
    pub fn total(&self) -> f64 {
        self.turbulence + self.dm + self.pyramid + self.lantern + self.reconstruction + self.strehl
    }
}

/// One run of the loop.
#[derive(Debug, Clone)]
pub struct LoopRun {
    /// Strehl at the lantern's entrance, per frame.
    pub strehl: Vec<f64>,
    /// Photons a frame on the pyramid's detector (`None`: noise free).
    pub pyramid_photons: Option<f64>,
    /// Frames on which the lantern path was applied.
    pub lantern_frames: usize,
    /// Mean over the lantern's frames (from `lantern_start_frame`, trusted or not) of the misfit
    /// of [`ControlSpec::lantern_misfit_max`]: how far the lantern model at the reconstructed
    /// coefficients is from the measured port intensities.
    pub mean_lantern_misfit: f64,
    /// The frame at which the flux guard ignored the lantern for good, if it did.
    pub lantern_tripped_at: Option<usize>,
    /// Frames on which each guard set the lantern aside (a frame may count under several).
    pub guard_frames: GuardFrames,
    /// The DM commands after the last frame.
    pub final_commands: Vec<f64>,
    pub times: StageTimes,
    /// Wall time of the real-time path on each frame from `lantern_start_frame` on, in seconds:
    /// the pyramid's reconstruction and, in a multi-WFS run, the lantern's (its signal, the
    /// reconstructor, the misfit and the guards, the filters), then the integrator; not the
    /// simulated optics. Timed inside a run, so runs in parallel share the cores and caches.
    pub realtime_s: Vec<f64>,
}

/// How often each guard of [`ControlSpec`] set the lantern aside in a run, in frames.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct GuardFrames {
    /// The flux guard (from its trip to the end of the run).
    pub flux: usize,
    /// The range guard: the lantern and the pyramid disagreed by more than `lantern_range_rad`.
    pub range: usize,
    /// The misfit guard: the model missed the ports by more than `lantern_misfit_max`.
    pub misfit: usize,
}

impl GuardFrames {
    /// Whether any guard acted.
    pub fn any(&self) -> bool {
        self.flux + self.range + self.misfit > 0
    }
}

/// Seconds since `start`, added to `slot`.
fn lap(slot: &mut f64, start: &mut Instant) {
    let now = Instant::now();
    *slot += (now - *start).as_secs_f64();
    *start = now;
}

/// A mismatch between the closed loop's parts.
fn mismatch(message: String) -> crate::error::LoopError {
    crate::error::LoopError::Mismatch {
        origin: "closed loop".into(),
        message,
    }
}

impl AoSystem {
    /// Puts the parts together; the NCPA must be sampled on the pupil.
    pub fn new(
        pupil: Pupil,
        dm: ModalDm,
        pyramid: ModulatedPyramid,
        pyramid_reconstructor: PyramidReconstructor,
        lantern: LanternWfs,
        ncpa: Vec<f64>,
    ) -> Result<Self> {
        if ncpa.len() != pupil.amplitude.len() {
            return Err(mismatch(format!(
                "the NCPA has {} samples, the pupil {}",
                ncpa.len(),
                pupil.amplitude.len()
            )));
        }
        Ok(Self {
            pupil,
            dm,
            pyramid,
            pyramid_reconstructor,
            lantern,
            ncpa,
            reference_pyramid: None,
            pyramid_photons: None,
        })
    }

    /// Counts photons on the pyramid's detector from `budget` (each run draws from a fresh
    /// generator of `seed`; the pyramid alone and beside the lantern count different means, so
    /// their draws are not common random numbers): the whole budget when the pyramid is alone,
    /// the rest after the lantern's share beside it. The lantern's own noise is its
    /// [`LanternWfs`]'s, which must count the budget's lantern photons.
    pub fn with_photon_budget(mut self, budget: PhotonBudget, seed: u64) -> Result<Self> {
        if self.lantern.photons() != Some(budget.lantern_photons) {
            return Err(mismatch(format!(
                "the photon budget gives the lantern {} photons a frame, the lantern counts {:?}",
                budget.lantern_photons,
                self.lantern.photons()
            )));
        }
        self.pyramid_photons = Some((budget, seed));
        Ok(self)
    }

    /// Computes the pyramid's reference through `pyramid` (a model of the sensing pyramid, on the
    /// same pupil and with as many signals) instead of the sensing pyramid, read by the same
    /// reconstructor.
    pub fn with_reference_pyramid(mut self, pyramid: ModulatedPyramid) -> Result<Self> {
        if pyramid.n_signals() != self.pyramid.n_signals() {
            return Err(mismatch(format!(
                "the reference pyramid has {} signals, the sensing one {}",
                pyramid.n_signals(),
                self.pyramid.n_signals()
            )));
        }
        self.reference_pyramid = Some(pyramid);
        Ok(self)
    }

    /// Runs `control.frames` frames through `screen` (consumed: each configuration gets its own
    /// copy of the same realisation); `progress` is called after every frame.
    pub fn run(
        &self,
        screen: InfinitePhaseScreen,
        config: Configuration,
        control: &ControlSpec,
        progress: &(dyn Fn() + Sync),
    ) -> Result<LoopRun> {
        self.run_observed(screen, config, control, progress, &mut |_| ())
    }

    /// [`Self::run`], showing `observe` each frame's field at the lantern and the pyramid's
    /// reading ([`FrameView`]) before the controller acts on them.
    pub fn run_observed(
        &self,
        mut screen: InfinitePhaseScreen,
        config: Configuration,
        control: &ControlSpec,
        progress: &(dyn Fn() + Sync),
        observe: &mut dyn FnMut(FrameView),
    ) -> Result<LoopRun> {
        let control = control.validated()?;
        let pixels = self.pupil.amplitude.len();
        let k = self.dm.n_modes();
        if let Configuration::Multi(r) = config
            && (r.n_ports() != self.lantern.model().n_ports() || r.n_modes() != self.lantern.model().n_modes())
        {
            return Err(mismatch(format!(
                "the {} reconstructor reads {} ports into {} modes, the lantern model has {} ports and {} modes",
                r.name(),
                r.n_ports(),
                r.n_modes(),
                self.lantern.model().n_ports(),
                self.lantern.model().n_modes()
            )));
        }
        let sensed = self.lantern.sensed_dm_modes();
        let alpha = filter_alpha(control.cutoff_hz, control.loop_rate_hz);
        let mut high = TemporalFilter::new(Band::High, alpha, sensed.len());
        let mut low = TemporalFilter::new(Band::Low, alpha, sensed.len());
        let mut integrator = LeakyIntegrator::new(control.gain, control.leak, k);
        integrator.nudge(0, control.initial_tip_rad);
        // Advanced and read on the lantern loop's frames only: the pyramid alone has no offset.
        let mut reference = PyramidReference::new(control.pyramid_reference_frames, k, pixels);
        // The lantern path's offset `g (H(p) + L(l) - p)` on the sensed modes.
        let mut offset = vec![0.0; sensed.len()];
        let dt = 1.0 / control.loop_rate_hz;
        let (mut turbulence, mut mirror) = (vec![0.0; pixels], vec![0.0; pixels]);
        let mut residual = vec![0.0; pixels];
        let mut field = vec![C64::default(); pixels];
        let beside_lantern = matches!(config, Configuration::Multi(_));
        let mut pyramid_noise = self
            .pyramid_photons
            .map(|(budget, seed)| (budget.pyramid_photons(beside_lantern), StdRng::seed_from_u64(seed)));
        let mut run = LoopRun {
            strehl: Vec::with_capacity(control.frames),
            pyramid_photons: pyramid_noise.as_ref().map(|(photons, _)| *photons),
            lantern_frames: 0,
            mean_lantern_misfit: 0.0,
            lantern_tripped_at: None,
            guard_frames: GuardFrames::default(),
            final_commands: Vec::new(),
            times: StageTimes::default(),
            realtime_s: Vec::with_capacity(control.frames.saturating_sub(control.lantern_start_frame)),
        };
        let mut t = StageTimes::default();
        let mut photon_draws = self.lantern.noise_generator();
        let (mut misfit_sum, mut misfit_frames) = (0.0, 0usize);
        let mut flux_guard = FluxGuard::new(control.lantern_flux_drop_max);
        for frame in 0..control.frames {
            let mut clock = Instant::now();
            let realtime_before = t.reconstruction;
            if frame > 0 {
                screen.advance(dt)?;
            }
            screen.phase_into(&mut turbulence);
            lap(&mut t.turbulence, &mut clock);
            self.dm.phase_into(integrator.commands(), &mut mirror);
            for ((r, a), b) in residual.iter_mut().zip(&turbulence).zip(&mirror) {
                *r = a - b;
            }
            lap(&mut t.dm, &mut clock);
            self.pupil.field_into(&residual, &mut field);
            let signal = match pyramid_noise.as_mut() {
                Some((photons, rng)) => self.pyramid.signal_with_photons(&field, *photons, rng),
                None => self.pyramid.signal(&field),
            };
            lap(&mut t.pyramid, &mut clock);
            let mut error = self.pyramid_reconstructor.reconstruct(&signal);
            lap(&mut t.reconstruction, &mut clock);
            // The lantern and the science camera see the NCPA.
            for (r, n) in residual.iter_mut().zip(&self.ncpa) {
                *r += n;
            }
            self.pupil.field_into(&residual, &mut field);
            // An observer's time counts with the science camera's, off the real-time path.
            observe(FrameView {
                frame,
                lantern_field: &field,
                pyramid_reading: &error,
            });
            lap(&mut t.strehl, &mut clock);
            if let Configuration::Multi(reconstructor) = config
                && frame + FLUX_WINDOW_FRAMES >= control.lantern_start_frame
            {
                let intensities = self.lantern.measure(&field, photon_draws.as_mut());
                lap(&mut t.lantern, &mut clock);
                let coupled = self.lantern.coupled_fraction(&intensities);
                if frame < control.lantern_start_frame {
                    flux_guard.observe_reference(coupled);
                } else {
                    let flux_holds = flux_guard.allows(frame, coupled);
                    let estimate = reconstructor.reconstruct(&self.lantern.signal(&intensities))?;
                    let misfit = self.lantern.misfit(&estimate, &intensities);
                    misfit_sum += misfit;
                    misfit_frames += 1;
                    let lantern_dm = self.lantern.to_dm(&estimate);
                    let pyramid_sensed: Vec<f64> = sensed.iter().map(|&j| error[j]).collect();
                    let lantern_sensed: Vec<f64> = sensed.iter().map(|&j| lantern_dm[j]).collect();
                    let disagreement = rms_difference(&pyramid_sensed, &lantern_sensed);
                    let in_range = disagreement <= control.lantern_range_rad;
                    let fits = self.lantern.reading_stands(
                        &estimate,
                        misfit,
                        &intensities,
                        &pyramid_sensed,
                        control.lantern_misfit_max,
                        control.lantern_range_rad,
                    );
                    let guards = &mut run.guard_frames;
                    guards.flux += usize::from(!flux_holds);
                    guards.range += usize::from(!in_range);
                    guards.misfit += usize::from(!fits);
                    let trusted = flux_holds && in_range && fits;
                    if trusted {
                        run.lantern_frames += 1;
                    }
                    let h = high.step(&pyramid_sensed);
                    let l = low.step(if trusted { &lantern_sensed } else { &pyramid_sensed });
                    let g = control.lantern_gain;
                    for (i, &j) in sensed.iter().enumerate() {
                        offset[i] = g * (h[i] + l[i] - pyramid_sensed[i]);
                        error[j] += offset[i];
                    }
                    if reference.advance() {
                        // A background refresh, timed with the pyramid's optics.
                        lap(&mut t.reconstruction, &mut clock);
                        let pyramid = self.reference_pyramid.as_ref().unwrap_or(&self.pyramid);
                        let optics = (&self.pupil, &self.dm, pyramid, &self.pyramid_reconstructor);
                        reference.refresh(optics, &sensed, &offset);
                        lap(&mut t.pyramid, &mut clock);
                    }
                    if reference.active() {
                        for (e, c) in error.iter_mut().zip(reference.crosstalk()) {
                            *e -= c;
                        }
                    }
                    lap(&mut t.reconstruction, &mut clock);
                }
            }
            integrator.update(&error);
            lap(&mut t.reconstruction, &mut clock);
            if frame >= control.lantern_start_frame {
                run.realtime_s.push(t.reconstruction - realtime_before);
            }
            run.strehl.push(strehl_on_axis(&field, &self.pupil.amplitude));
            lap(&mut t.strehl, &mut clock);
            progress();
        }
        run.times = t;
        run.final_commands = integrator.commands().to_vec();
        run.mean_lantern_misfit = misfit_sum / misfit_frames.max(1) as f64;
        run.lantern_tripped_at = flux_guard.tripped_at();
        Ok(run)
    }
}

/// RMS of `a - b` over their elements (0 for none): how far two readings of the sensed modes
/// are apart.
pub(crate) fn rms_difference(a: &[f64], b: &[f64]) -> f64 {
    let squared: f64 = a.iter().zip(b).map(|(x, y)| (x - y).powi(2)).sum();
    (squared / a.len().max(1) as f64).sqrt()
}

/// How many final frames of a run of `frames` the eventual Strehl averages: the last 400 (the
/// paper's), or the last 40 % of shorter runs.
pub fn eventual_frames(frames: usize) -> usize {
    if frames >= 1000 {
        400
    } else {
        ((frames as f64 * 0.4).round() as usize).max(1)
    }
}

/// Mean over the last [`eventual_frames`] frames (the paper's eventual Strehl).
pub fn eventual_strehl(strehl: &[f64]) -> f64 {
    let tail = &strehl[strehl.len().saturating_sub(eventual_frames(strehl.len()))..];
    tail.iter().sum::<f64>() / tail.len() as f64
}

/// Frames of the window after the loop has settled that [`strehl_drift`] compares with the
/// eventual one.
pub const DRIFT_WINDOW_FRAMES: usize = 100;

/// How far a run's Strehl moves from the [`DRIFT_WINDOW_FRAMES`] frames from `settled_frame` on
/// to its eventual window: the eventual Strehl minus that window's mean. Near zero for a loop in
/// a steady state; negative where it drifts (the paper's 400-mode DM behind its 30-pixel pyramid
/// camera, docs/closed-loop.md, "The pyramid alone drifts"). `None` when the window does not end
/// before the eventual one begins.
pub fn strehl_drift(strehl: &[f64], settled_frame: usize) -> Option<f64> {
    let end = settled_frame + DRIFT_WINDOW_FRAMES;
    if end > strehl.len().saturating_sub(eventual_frames(strehl.len())) {
        return None;
    }
    let settled = strehl[settled_frame..end].iter().sum::<f64>() / DRIFT_WINDOW_FRAMES as f64;
    Some(eventual_strehl(strehl) - settled)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A steady run does not drift; a linear fall of `r` a frame drifts by `r` times the
    /// distance between the two windows' centres; a run too short for both windows gives none.
    #[test]
    fn strehl_drift_is_the_eventual_window_minus_the_settled_one() {
        assert!(strehl_drift(&[0.8; 1000], 100).unwrap().abs() < 1e-14);
        let rate = 1e-4;
        let falling: Vec<f64> = (0..1000).map(|f| 0.9 - rate * f as f64).collect();
        // Centres at frames 149.5 and 799.5.
        let drift = strehl_drift(&falling, 100).unwrap();
        assert!((drift + rate * 650.0).abs() < 1e-12, "{drift}");
        // 300 frames: the eventual window is the last 120, from frame 180, after 100..200 ends.
        assert_eq!(strehl_drift(&falling[..300], 100), None);
        assert!(strehl_drift(&falling[..350], 100).is_some());
    }
}
