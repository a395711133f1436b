//! A closed-loop scenario as TOML (`examples/paper-scao.toml` is the paper's system): telescope,
//! turbulence, DM, pyramid, lantern, control and NCPA. Every table and field has the paper's
//! default, so a file only states what differs; unknown fields are refused.

use std::path::{Path, PathBuf};

use lantern_model::toml_errors::describe_toml_error;
use lantern_model::zernike::ZernikeBasis;
use serde::{Deserialize, Serialize};

use crate::closed_loop::ControlSpec;
use crate::error::{LoopError, Result, parameter_error, require_positive};
use crate::pupil::{Pupil, TelescopeSpec};
use crate::pyramid::PyramidSpec;
use crate::pyramid_calibration::PyramidCalibrationSpec;
use crate::turbulence::ScreenSpec;

/// One frozen-flow layer and the strengths to study.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TurbulenceSpec {
    /// `D / r0` at `r0_wavelength_m`, one run per value.
    pub d_over_r0: Vec<f64>,
    /// The wavelength at which `d_over_r0` is given. The paper's code gives r0 to hcipy's
    /// `Cn_squared_from_fried_parameter`, whose reference is 500 nm; the telescope's wavelength
    /// gives `D / r0` at the sensing wavelength.
    pub r0_wavelength_m: f64,
    pub outer_scale_m: f64,
    pub wind_speed_m_per_s: f64,
    /// Direction the screen moves, from +x towards +y.
    pub wind_direction_deg: f64,
}

impl Default for TurbulenceSpec {
    fn default() -> Self {
        Self {
            d_over_r0: vec![8.0, 16.0, 32.0, 64.0],
            r0_wavelength_m: 500e-9,
            outer_scale_m: 50.0,
            wind_speed_m_per_s: 10.0,
            wind_direction_deg: 0.0,
        }
    }
}

impl TurbulenceSpec {
    /// `D / r0` at the telescope's (sensing) wavelength for `d_over_r0` given at
    /// `r0_wavelength_m`: r0 grows as `lambda^(6/5)` (Fried 1966; `r0^(-5/3) = 0.423 k^2 int Cn^2`).
    pub fn d_over_r0_at_sensing(&self, telescope: &TelescopeSpec, d_over_r0: f64) -> Result<f64> {
        require_positive("turbulence", "d_over_r0", d_over_r0, "a positive number")?;
        require_positive(
            "turbulence",
            "r0_wavelength_m",
            self.r0_wavelength_m,
            "a positive wavelength",
        )?;
        Ok(d_over_r0 * (self.r0_wavelength_m / telescope.wavelength_m).powf(6.0 / 5.0))
    }

    /// The phase screen of one `D / r0` (at `r0_wavelength_m`) on the pupil, in radians at the
    /// telescope's wavelength.
    pub fn screen(&self, telescope: &TelescopeSpec, d_over_r0: f64) -> Result<ScreenSpec> {
        let sensing = self.d_over_r0_at_sensing(telescope, d_over_r0)?;
        let direction = self.wind_direction_deg.to_radians();
        Ok(ScreenSpec {
            pixels: telescope.pupil_pixels,
            pixel_m: telescope.diameter_m / telescope.pupil_pixels as f64,
            r0_m: telescope.diameter_m / sensing,
            outer_scale_m: self.outer_scale_m,
            velocity_m_per_s: [
                self.wind_speed_m_per_s * direction.cos(),
                self.wind_speed_m_per_s * direction.sin(),
            ],
        })
    }
}

/// The deformable mirror.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DmSpec {
    /// Zernike modes from Noll 2 (the paper's 20 x 20-actuator DM: 400, its code's
    /// `make_zernike_basis(20**2, D, pupil_grid, starting_mode=2)`).
    pub modes: usize,
}

impl Default for DmSpec {
    fn default() -> Self {
        Self { modes: 400 }
    }
}

/// Which lantern the loop uses.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LanternSpec {
    /// A lantern model `.npz` (a BPM basis made into a model, or a bench-fitted one), relative
    /// to the scenario file; `None`: the ideal lantern on `pupil_pixels`.
    pub model: Option<PathBuf>,
    /// The lantern whose ports the loop measures (`.npz`, relative to the scenario file), when it
    /// is not `model`: e.g. the BPM lantern as the bench and its characterization-fitted model
    /// for the reconstructors; `None`: the model makes the ports too.
    pub truth_model: Option<PathBuf>,
    /// Pupil pixels of the ideal lantern's model (must divide the loop's).
    pub pupil_pixels: usize,
    /// Seed of the ideal lantern's propagation matrix.
    pub seed: u64,
    /// Trained network weights for the `nn` configuration, relative to the scenario file.
    pub network: Option<PathBuf>,
    /// Networks for given photon levels (`[[lantern.networks_at_photons]]`, each trained at its
    /// level, `lantern nn train --photons`): at a level listed here the `nn` configuration (and,
    /// with `gradient_start = "network"`, the gradient solve's start) reads its own network, at
    /// the others `network`. A level must be one the study runs.
    pub networks_at_photons: Vec<NetworkAtPhotons>,
    /// Photons per frame entering the lantern's focal plane, Poisson noise on its ports; none:
    /// noise free, as the paper.
    pub photons: Option<f64>,
    /// Scale the ports to the unaberrated model's total flux before reconstruction (a departure
    /// from the paper, `LanternWfs::signal`); false: the raw intensities, as the paper.
    pub normalise_flux: bool,
    /// Where the `gradient` configuration's local solve starts each frame.
    pub gradient_start: GradientStart,
    /// With `photons`, the `gradient` configuration's solve stops at the first iterate that
    /// explains the ports to within their Poisson noise (the discrepancy principle,
    /// `lantern_model::GradientSettings::noise_photons`) instead of fitting the noise (the
    /// default); false: it solves to convergence whatever the flux.
    pub gradient_noise_stop: bool,
    /// The lantern's share, in (0, 1), of one photon budget split with the pyramid
    /// ([`crate::PhotonBudget`]): with `photons` set, the pyramid's detector counts photons too,
    /// `photons (1 - s) / s` a frame beside the lantern and the whole `photons / s` alone; none:
    /// the pyramid noise free (the paper).
    pub photon_share: Option<f64>,
}

/// A network trained for one photon level of the lantern.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NetworkAtPhotons {
    /// Photons a frame into the lantern at which this network reads the ports.
    pub photons: f64,
    /// Its weights (`.npz`), relative to the scenario file.
    pub network: PathBuf,
}

/// The first photon level that two of `networks` share, if any.
pub fn repeated_photon_level(networks: &[NetworkAtPhotons]) -> Option<f64> {
    networks
        .iter()
        .enumerate()
        .find(|(i, at)| networks[..*i].iter().any(|o| o.photons == at.photons))
        .map(|(_, at)| at.photons)
}

/// The warm start of the loop's gradient solve (a local Levenberg-Marquardt fit of the model to
/// the ports, which ends in the basin it starts in).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum GradientStart {
    /// The linear reconstructor's reading: linear in the ports, so photon noise moves it by an
    /// error of zero mean (to first order) that grows as one over the square root of the flux.
    Linear,
    /// The network's reading (needs a network): a wider capture range, but a network trained
    /// noise free reads low-flux ports far from its training set, and the solve ends in the
    /// basin its start lies in (on the paper's system at 50 photons, docs/results.md, the worse one).
    Network,
}

impl Default for LanternSpec {
    fn default() -> Self {
        Self {
            model: None,
            truth_model: None,
            pupil_pixels: 60,
            seed: 1,
            network: None,
            networks_at_photons: Vec::new(),
            photons: None,
            normalise_flux: true,
            gradient_start: GradientStart::Linear,
            gradient_noise_stop: true,
            photon_share: None,
        }
    }
}

/// A static non-common-path aberration in Zernike modes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NcpaSpec {
    pub nolls: Vec<usize>,
    pub rad: Vec<f64>,
}

impl Default for NcpaSpec {
    /// The paper's: 0.3 rad of focus.
    fn default() -> Self {
        Self {
            nolls: vec![4],
            rad: vec![0.3],
        }
    }
}

impl NcpaSpec {
    /// The NCPA's phase on the pupil (zero outside).
    pub fn phase(&self, pupil: &Pupil) -> Result<Vec<f64>> {
        if self.nolls.len() != self.rad.len() {
            return Err(parameter_error(
                "ncpa",
                "rad",
                format!("{} values", self.rad.len()),
                &format!("one per Noll index ({})", self.nolls.len()),
            ));
        }
        if let Some(bad) = self.rad.iter().find(|v| !v.is_finite()) {
            return Err(parameter_error("ncpa", "rad", bad, "finite radians"));
        }
        let basis = ZernikeBasis::new(&pupil.grid, pupil.spec.diameter_m, &self.nolls)?;
        let mut phase = vec![0.0; pupil.amplitude.len()];
        for (i, &c) in self.rad.iter().enumerate() {
            for ((p, z), a) in phase.iter_mut().zip(basis.mode(i)).zip(&pupil.amplitude) {
                *p += c * z * a;
            }
        }
        Ok(phase)
    }
}

/// The whole scenario.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct Scenario {
    pub telescope: TelescopeSpec,
    pub turbulence: TurbulenceSpec,
    pub dm: DmSpec,
    pub pyramid: PyramidSpec,
    pub pyramid_calibration: PyramidCalibrationSpec,
    pub lantern: LanternSpec,
    pub control: ControlSpec,
    pub ncpa: NcpaSpec,
}

impl Scenario {
    /// Reads and checks a scenario; the lantern's paths become relative to the file's folder.
    pub fn load(path: &Path) -> Result<Self> {
        let scenario_error = |message: String| LoopError::Scenario {
            path: path.to_path_buf(),
            message,
        };
        let text = std::fs::read_to_string(path).map_err(|e| scenario_error(format!("cannot read: {e}")))?;
        let mut scenario: Scenario =
            toml::from_str(&text).map_err(|e| scenario_error(describe_toml_error(&text, &e)))?;
        let folder = path.parent().unwrap_or(Path::new("."));
        let lantern = &mut scenario.lantern;
        for file in [&mut lantern.model, &mut lantern.truth_model, &mut lantern.network]
            .into_iter()
            .flatten()
            .chain(lantern.networks_at_photons.iter_mut().map(|n| &mut n.network))
        {
            if file.is_relative() {
                *file = folder.join(&*file);
            }
        }
        scenario.validate().map_err(|e| scenario_error(e.to_string()))?;
        Ok(scenario)
    }

    /// Checks the parts that can be checked without building them.
    pub fn validate(&self) -> Result<()> {
        Pupil::new(self.telescope)?;
        self.control.validated()?;
        if self.turbulence.d_over_r0.is_empty() {
            return Err(parameter_error("turbulence", "d_over_r0", "[]", "at least one value"));
        }
        for &d in &self.turbulence.d_over_r0 {
            self.turbulence.screen(&self.telescope, d)?;
        }
        if self.lantern.pupil_pixels == 0 || self.telescope.pupil_pixels % self.lantern.pupil_pixels != 0 {
            return Err(parameter_error(
                "lantern",
                "pupil_pixels",
                self.lantern.pupil_pixels,
                &format!("a divisor of telescope.pupil_pixels = {}", self.telescope.pupil_pixels),
            ));
        }
        if let Some(photons) = self.lantern.photons {
            require_positive("lantern", "photons", photons, "photons per frame > 0")?;
        }
        for at in &self.lantern.networks_at_photons {
            require_positive(
                "lantern",
                "networks_at_photons.photons",
                at.photons,
                "photons per frame > 0",
            )?;
        }
        if let Some(photons) = repeated_photon_level(&self.lantern.networks_at_photons) {
            return Err(parameter_error(
                "lantern",
                "networks_at_photons.photons",
                photons,
                "one network a photon level",
            ));
        }
        if let Some(share) = self.lantern.photon_share {
            crate::PhotonBudget::new(self.lantern.photons.unwrap_or(1.0), share)?;
        }
        Ok(())
    }
}
