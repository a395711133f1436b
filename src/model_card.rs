//! The model card: a JSON file written beside a lantern-model `.npz` (same stem) that records
//! where the model came from. The `.npz` itself holds exactly design.md's arrays.

use std::path::{Path, PathBuf};

use lantern_model::Injection;
use lantern_model::ideal_lantern::{IdealLantern, IdealLanternSpec};
use serde::{Deserialize, Serialize};

use crate::cli_error::CliError;

/// One LP mode of the basis, as recorded.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ModeRecord {
    pub label: String,
    pub effective_index: f64,
}

/// Provenance of a lantern model.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ModelCard {
    pub basis: String,
    pub seed: u64,
    pub injection: Injection,
    pub ideal_lantern: Option<IdealLanternSpec>,
    pub entrance_v_number: Option<f64>,
    pub guided_modes: Option<usize>,
    pub kept_modes: Vec<ModeRecord>,
    pub dropped_modes: Vec<ModeRecord>,
    pub noll_modes: Vec<usize>,
}

impl ModelCard {
    /// The card of an ideal lantern.
    pub fn ideal(
        spec: &IdealLanternSpec,
        lantern: &IdealLantern,
        injection: &Injection,
        nolls: &[usize],
        seed: u64,
    ) -> Self {
        let record = |modes: &[lantern_model::fibre_modes::LpMode]| {
            modes
                .iter()
                .map(|m| ModeRecord {
                    label: m.label(),
                    effective_index: m.effective_index,
                })
                .collect()
        };
        Self {
            basis: "ideal".into(),
            seed,
            injection: *injection,
            ideal_lantern: Some(*spec),
            entrance_v_number: Some(lantern.entrance.v_number()),
            guided_modes: Some(lantern.kept.len() + lantern.dropped.len()),
            kept_modes: record(&lantern.kept),
            dropped_modes: record(&lantern.dropped),
            noll_modes: nolls.to_vec(),
        }
    }

    /// The card of a model built from a basis file.
    pub fn from_file(path: &Path, injection: &Injection, nolls: &[usize]) -> Self {
        Self {
            basis: format!("file {}", path.display()),
            seed: 0,
            injection: *injection,
            ideal_lantern: None,
            entrance_v_number: None,
            guided_modes: None,
            kept_modes: Vec::new(),
            dropped_modes: Vec::new(),
            noll_modes: nolls.to_vec(),
        }
    }

    /// The card's path for a model file: `model.npz` -> `model.json`.
    pub fn path_for(model: &Path) -> PathBuf {
        model.with_extension("json")
    }

    /// Writes the card beside `model`.
    pub fn save_beside(&self, model: &Path) -> Result<(), CliError> {
        let path = Self::path_for(model);
        let text = serde_json::to_string_pretty(self).expect("a model card serialises");
        std::fs::write(&path, text).map_err(|e| CliError::io(&path, e))
    }

    /// Reads the card beside `model`, if there is one and it parses.
    pub fn load_beside(model: &Path) -> Option<Self> {
        let text = std::fs::read_to_string(Self::path_for(model)).ok()?;
        serde_json::from_str(&text).ok()
    }

    /// One sentence on the basis, for `model info` and the report.
    pub fn describe(&self) -> String {
        let labels = |m: &[ModeRecord]| m.iter().map(|r| r.label.as_str()).collect::<Vec<_>>().join(", ");
        match (self.entrance_v_number, self.guided_modes) {
            (Some(v), Some(guided)) => format!(
                "ideal lantern (seed {}): the entrance (V = {v:.3}) guides {guided} LP modes; kept the {} with the highest effective index ({}); dropped {}",
                self.seed,
                self.kept_modes.len(),
                labels(&self.kept_modes),
                if self.dropped_modes.is_empty() {
                    "none".into()
                } else {
                    labels(&self.dropped_modes)
                }
            ),
            _ => format!("{} (propagation matrix: the identity)", self.basis),
        }
    }
}
