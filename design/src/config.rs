//! A design study's configuration (TOML): the base design, its free parameters and bounds, the
//! figures of merit, the objective's weights, the search, and the two fidelity levels. Every
//! table defaults to the paper's lantern and a Nelder-Mead search on the coarse BPM.

use std::path::Path;

use lantern_model::toml_errors::describe_toml_error;
use serde::{Deserialize, Serialize};

use crate::design_space::{DesignSpace, FreeParameter};
use crate::error::{DesignError, Result};
use crate::fidelity::Fidelity;
use crate::figures_of_merit::MeritSettings;
use crate::lantern_design::LanternDesign;
use crate::objective::ObjectiveWeights;
use crate::search::{Method, SearchSettings};
use crate::tolerance::ToleranceBox;

/// The search, refinement and verification levels.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FidelityLevels {
    pub fast: Fidelity,
    /// Where `[refine]` polishes the fast winner (none: no refinement).
    pub refine: Option<Fidelity>,
    pub full: Fidelity,
}

impl Default for FidelityLevels {
    fn default() -> Self {
        Self {
            fast: Fidelity::coarse(),
            refine: None,
            full: Fidelity::full(),
        }
    }
}

/// A second, local search from the fast winner on `[fidelity.refine]`: Nelder-Mead with a
/// simplex of `step` (a fraction of each range), `iterations` steps (0: none).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RefineSettings {
    pub iterations: u64,
    pub step: f64,
}

impl Default for RefineSettings {
    fn default() -> Self {
        Self {
            iterations: 0,
            step: 0.01,
        }
    }
}

impl RefineSettings {
    /// The refinement as a search.
    pub fn search(&self, seed: u64) -> SearchSettings {
        SearchSettings {
            method: Method::NelderMead,
            iterations: self.iterations,
            seed,
            step: self.step,
            ..SearchSettings::default()
        }
    }
}

/// A batch sweep: `samples` designs of a seeded Latin hypercube over the free parameters.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SweepSettings {
    pub samples: usize,
    pub seed: u64,
}

impl Default for SweepSettings {
    fn default() -> Self {
        Self { samples: 32, seed: 1 }
    }
}

/// The whole configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DesignConfig {
    /// Pupil pixels across the telescope pupil of the lantern models.
    pub pupil_pixels: usize,
    pub design: LanternDesign,
    pub free: Vec<FreeParameter>,
    pub merit: MeritSettings,
    pub objective: ObjectiveWeights,
    pub search: SearchSettings,
    pub refine: RefineSettings,
    pub fidelity: FidelityLevels,
    pub sweep: SweepSettings,
    /// Fabrication and alignment errors: the tolerance study's box, and the robust objective.
    pub tolerance: ToleranceBox,
}

impl Default for DesignConfig {
    fn default() -> Self {
        Self {
            pupil_pixels: 60,
            design: LanternDesign::default(),
            free: Vec::new(),
            merit: MeritSettings::default(),
            objective: ObjectiveWeights::default(),
            search: SearchSettings::default(),
            refine: RefineSettings::default(),
            fidelity: FidelityLevels::default(),
            sweep: SweepSettings::default(),
            tolerance: ToleranceBox::default(),
        }
    }
}

impl DesignConfig {
    /// Parses a configuration; errors name the line.
    pub fn from_toml(text: &str, origin: &str) -> Result<Self> {
        let config: Self =
            toml::from_str(text).map_err(|e| DesignError::config(origin, describe_toml_error(text, &e)))?;
        config.space(origin)?;
        if config.pupil_pixels < 8 {
            return Err(DesignError::config(origin, "pupil_pixels must be at least 8"));
        }
        if config.sweep.samples == 0 {
            return Err(DesignError::config(origin, "[sweep] samples must be at least 1"));
        }
        config.merit.validated()?;
        config.tolerance.validated()?;
        if config.merit.range_samples == 0 && config.objective.range != 0.0 {
            return Err(DesignError::config(
                origin,
                format!(
                    "[merit] range_samples = 0 computes no range figure, but [objective] range = {} weighs it: set range_samples > 0 or range = 0",
                    config.objective.range
                ),
            ));
        }
        config.design.check_modes()?;
        Ok(config)
    }

    /// Reads a configuration file.
    pub fn load(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| DesignError::io(path, e))?;
        Self::from_toml(&text, &path.display().to_string())
    }

    /// The design space it defines.
    pub fn space(&self, origin: &str) -> Result<DesignSpace> {
        DesignSpace::new(self.design.clone(), self.free.clone(), origin)
    }
}
