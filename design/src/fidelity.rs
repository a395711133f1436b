//! Fidelity levels: how a design becomes a lantern model. The search runs on a fast level (the
//! ideal lantern of the entrance section, or a coarse-grid beam propagation) and the winner is
//! verified on the full one (the paper's BPM grid).

use std::path::Path;

use lantern_model::bpm::BpmSettings;
use lantern_model::bpm_basis::BasisRun;
use lantern_model::ideal_lantern::IdealLanternSpec;
use lantern_model::input_basis::InputBasis;
use lantern_model::lantern_geometry::LanternGeometry;
use lantern_model::{C64, Injection, LanternModel, LanternOptics};
use serde::{Deserialize, Serialize};

use crate::error::Result;

/// A way of turning a design into a lantern model.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "model", rename_all = "kebab-case", deny_unknown_fields)]
pub enum Fidelity {
    /// The guided LP modes of the entrance (cladding radius, cladding index, jacket NA), mixed by
    /// a seeded Haar-random unitary. Blind to the cores and the taper; a second per design.
    Ideal { unitary_seed: u64 },
    /// Beam propagation of every port (`lantern bpm`) on this grid. The grid widens itself
    /// when a design's large end would not fit inside the absorbing layers.
    Bpm {
        dx_um: f64,
        dz_um: f64,
        width_um: f64,
        pml_cells: usize,
        /// Richardson's extrapolation from a second solve at dz/2 (`lantern bpm`'s default; 3x the
        /// cost of one solve).
        #[serde(default = "default_richardson")]
        richardson: bool,
    },
}

fn default_richardson() -> bool {
    BpmSettings::default().richardson
}

impl Fidelity {
    /// `lantern bpm`'s default: the paper's grid (1 um, 512 um, 8 PML cells) at dz = 25 um,
    /// extrapolated with a solve at 12.5 um.
    pub fn full() -> Self {
        Self::from_settings(&BpmSettings::default())
    }

    /// The level of a beam propagation's settings.
    pub fn from_settings(s: &BpmSettings) -> Self {
        Self::Bpm {
            dx_um: s.dx_um,
            dz_um: s.dz_um,
            width_um: s.width_um,
            pml_cells: s.pml_cells,
            richardson: s.richardson,
        }
    }

    /// The default search level: one solve on a grid 2x coarser across (2 um at the large end)
    /// at dz = 100 um, 352 um wide. It is biased, so the winner is verified on the full level.
    pub fn coarse() -> Self {
        Self::Bpm {
            dx_um: 2.0,
            dz_um: 100.0,
            width_um: 352.0,
            pml_cells: 8,
            richardson: false,
        }
    }

    /// Short description for reports.
    pub fn describe(&self) -> String {
        match self {
            Self::Ideal { unitary_seed } => format!("ideal lantern (Haar unitary, seed {unitary_seed})"),
            Self::Bpm {
                dx_um,
                dz_um,
                width_um,
                richardson,
                ..
            } => format!(
                "BPM on a {width_um} um grid at {dx_um} um, dz = {dz_um} um{}",
                if *richardson {
                    format!(" extrapolated with dz = {} um", 0.5 * dz_um)
                } else {
                    String::new()
                }
            ),
        }
    }

    /// The beam-propagation run of `geometry` at this level (`None` for the ideal lantern).
    pub fn basis_run(&self, geometry: &LanternGeometry) -> Result<Option<BasisRun>> {
        let &Self::Bpm {
            dx_um,
            dz_um,
            width_um,
            pml_cells,
            richardson,
        } = self
        else {
            return Ok(None);
        };
        let large_end_um = geometry.cladding_radius_um * geometry.taper_factor.max(1.0);
        // Room for the large end, 10% of it to spare, and the absorbing cells, in whole pixels.
        let needed_um = 2.0 * (1.1 * large_end_um + pml_cells as f64 * dx_um);
        let width_um = width_um.max((needed_um / (2.0 * dx_um)).ceil() * 2.0 * dx_um);
        let settings = BpmSettings {
            dx_um,
            dz_um,
            width_um,
            pml_cells,
            richardson,
            ..BpmSettings::default()
        };
        Ok(Some(
            BasisRun {
                geometry: geometry.clone(),
                settings,
                reference_index: None,
                window_um: entrance_window_um(geometry, 128.0),
            }
            .validated()?,
        ))
    }

    /// The collapsed lantern model of `geometry` behind `injection`, sensing the Zernike modes
    /// `nolls`. Ports already in `cache_dir` are reused; `on_step` is called after every BPM step.
    pub fn model(
        &self,
        geometry: &LanternGeometry,
        injection: Injection,
        nolls: &[usize],
        cache_dir: Option<&Path>,
        on_step: &(dyn Fn() + Sync),
    ) -> Result<LanternModel> {
        let (basis, propagation) = match self {
            Self::Ideal { unitary_seed } => {
                let spec = IdealLanternSpec {
                    entrance_radius_um: geometry.cladding_radius_um,
                    entrance_index: geometry.cladding_index,
                    jacket_index: geometry.jacket_index,
                    ports: geometry.ports(),
                    window_pixels: entrance_window_um(geometry, 96.0).round() as usize,
                    window_pitch_um: 1.0,
                };
                let lantern = spec.build(geometry.wavelength_um, *unitary_seed)?;
                (lantern.basis, lantern.propagation)
            }
            Self::Bpm { .. } => {
                let run = self.basis_run(geometry)?.expect("a BPM level has a run");
                let ports = run.propagate_all(cache_dir, on_step)?;
                let (window, _) = run.window()?;
                let n = ports.len();
                let fields = ports.into_iter().flat_map(|p| p.field).collect();
                let labels = (0..n).map(|p| format!("port {p}")).collect();
                let mut identity = vec![C64::new(0.0, 0.0); n * n];
                for p in 0..n {
                    identity[p * n + p] = C64::new(1.0, 0.0);
                }
                (InputBasis::new(window, fields, labels)?, identity)
            }
        };
        let optics = LanternOptics::new(injection, nolls, basis, propagation)?;
        Ok(optics.collapse()?)
    }
}

/// Side of the focal window around the entrance, in proportion to the cladding radius: for the
/// paper's 18.5 um, 96 um for the ideal lantern (as `lantern model build`) and 128 um for a
/// BPM basis (as `lantern bpm`, so the paper's ports are shared through the cache); at least 32 um.
fn entrance_window_um(geometry: &LanternGeometry, paper_window_um: f64) -> f64 {
    (paper_window_um / 18.5 * geometry.cladding_radius_um).max(32.0)
}
