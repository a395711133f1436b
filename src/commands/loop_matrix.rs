//! The loop matrix: each multi-WFS configuration's eventual Strehl against the pyramid alone's on
//! the same turbulence and photon draws, for every seed, lantern photon level and D/r0, with the
//! frames on which the lantern's guards set it aside; `matrix.csv`, the per-cell statistics in
//! `matrix_cells.csv`, the heat map `matrix.png` and the counts in `summary.json`.
//!
//! One run's difference is not the lantern's alone: beyond the pyramid's linear range (high D/r0)
//! the loop amplifies any change of its state, and the pyramid alone started 1e-6 rad of tip away
//! (`ControlSpec::initial_tip_rad`) ends up to a few hundredths of Strehl from the unperturbed run
//! on the same turbulence. The matrix measures that sensitivity at each D/r0 and
//! judges a configuration on the mean of its differences over the seeds: a cell loses when that
//! mean is below `-LOSS_TOLERANCE` by more than two standard errors.

use std::path::Path;

use lantern_loop::{Scenario, eventual_strehl};
use serde_json::json;

use super::closed_loop::{LoopStudy, PhotonLevel, photons_label};
use crate::cli_error::CliError;
use crate::plot::{HeatPanel, heat_panels};

/// How far below the pyramid alone a multi-WFS configuration may end and still count as not
/// losing: in a run, and in a cell's mean over the seeds beyond two standard errors.
pub const LOSS_TOLERANCE: f64 = 0.005;

/// One multi-WFS run beside the pyramid alone's run on the same seed, photons and D/r0.
pub struct Cell {
    pub config: String,
    pub seed: u64,
    pub lantern_photons: PhotonLevel,
    pub d_over_r0: f64,
    pub eventual: f64,
    /// The pyramid alone's (`None` when `single` was not run).
    pub single: Option<f64>,
    /// Photons a frame on the pyramid alone's detector (`None`: noise free), which with a
    /// shared photon budget differ by photon level.
    pub pyramid_photons: Option<f64>,
    /// The perturbed pyramid alone's on the same seed, photons and D/r0 (`None` when not run).
    pub single_perturbed: Option<f64>,
    pub tripped_at: Option<usize>,
    pub guard_frames: lantern_loop::GuardFrames,
}

impl Cell {
    /// Eventual Strehl minus the pyramid alone's (NaN without it).
    pub fn difference(&self) -> f64 {
        self.single.map_or(f64::NAN, |s| self.eventual - s)
    }
}

/// The cells of `study`, in its runs' order.
fn cells(study: &LoopStudy) -> Vec<Cell> {
    let eventual = |r: &super::closed_loop::RunSummary| eventual_strehl(&r.run.strehl);
    let same_cell = |s: &super::closed_loop::RunSummary, r: &super::closed_loop::RunSummary| {
        s.seed == r.seed && s.lantern_photons == r.lantern_photons && s.d_over_r0 == r.d_over_r0
    };
    study
        .runs
        .iter()
        .filter(|r| r.config != "single")
        .map(|r| {
            let single = study.runs.iter().find(|s| s.config == "single" && same_cell(s, r));
            Cell {
                config: r.config.clone(),
                seed: r.seed,
                lantern_photons: r.lantern_photons,
                d_over_r0: r.d_over_r0,
                eventual: eventual(r),
                single: single.map(eventual),
                pyramid_photons: single.and_then(|s| s.run.pyramid_photons),
                single_perturbed: study.perturbed.iter().find(|s| same_cell(s, r)).map(eventual),
                tripped_at: r.run.lantern_tripped_at,
                guard_frames: r.run.guard_frames,
            }
        })
        .collect()
}

pub fn write_csv(path: &Path, matrix: &Matrix) -> Result<(), CliError> {
    let mut csv = String::from(
        "config,seed,lantern_photons,d_over_r0,eventual_strehl,single_eventual_strehl,difference,single_perturbed_eventual_strehl,lantern_tripped_at,flux_guard_frames,range_guard_frames,misfit_guard_frames\n",
    );
    for c in &matrix.cells {
        csv += &format!(
            "{},{},{},{},{:.6},{},{},{},{},{},{},{}\n",
            c.config,
            c.seed,
            photons_label(c.lantern_photons),
            c.d_over_r0,
            c.eventual,
            c.single.map_or(String::new(), |s| format!("{s:.6}")),
            c.single.map_or(String::new(), |_| format!("{:.6}", c.difference())),
            c.single_perturbed.map_or(String::new(), |s| format!("{s:.6}")),
            c.tripped_at.map_or(String::new(), |f| f.to_string()),
            c.guard_frames.flux,
            c.guard_frames.range,
            c.guard_frames.misfit,
        );
    }
    std::fs::write(path, csv).map_err(|e| CliError::io(path, e))
}

/// The loop's own sensitivity at one D/r0 and pyramid photon level.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sensitivity {
    pub d_over_r0: f64,
    /// Photons a frame on the pyramid alone's detector (`None`: noise free, every photon level
    /// of the lantern alike).
    pub pyramid_photons: Option<f64>,
    /// RMS over the seeds of the perturbed pyramid alone's eventual Strehl minus the pyramid
    /// alone's.
    pub rms_difference: f64,
}

/// The loop's own sensitivity at each D/r0 and pyramid photon level of `study`'s perturbed runs,
/// in their order: the RMS over seeds of the perturbed pyramid alone's eventual Strehl minus the
/// pyramid alone's on the same seed and photon level (each seed's run counted once, whatever the
/// lantern's photon levels it served).
fn sensitivity(study: &LoopStudy) -> Vec<Sensitivity> {
    let eventual = |r: &super::closed_loop::RunSummary| eventual_strehl(&r.run.strehl);
    // Per (D/r0, pyramid photons): each seed's squared difference.
    type SeedSquares = Vec<(u64, f64)>;
    let mut squares: Vec<((f64, Option<f64>), SeedSquares)> = Vec::new();
    for p in &study.perturbed {
        let Some(single) = study.runs.iter().find(|s| {
            s.config == "single"
                && s.seed == p.seed
                && s.lantern_photons == p.lantern_photons
                && s.d_over_r0 == p.d_over_r0
        }) else {
            continue;
        };
        let square = (eventual(p) - eventual(single)).powi(2);
        let key = (p.d_over_r0, p.run.pyramid_photons);
        match squares.iter_mut().find(|(k, _)| *k == key) {
            Some((_, seeds)) if seeds.iter().any(|(seed, _)| *seed == p.seed) => {}
            Some((_, seeds)) => seeds.push((p.seed, square)),
            None => squares.push((key, vec![(p.seed, square)])),
        }
    }
    squares
        .into_iter()
        .map(|((d_over_r0, pyramid_photons), seeds)| Sensitivity {
            d_over_r0,
            pyramid_photons,
            rms_difference: (seeds.iter().map(|(_, q)| q).sum::<f64>() / seeds.len() as f64).sqrt(),
        })
        .collect()
}

/// One configuration at one photon level and D/r0, over the seeds.
pub struct CellStats {
    pub config: String,
    pub lantern_photons: PhotonLevel,
    pub d_over_r0: f64,
    /// The pyramid alone's photons a frame ([`Cell::pyramid_photons`]).
    pub pyramid_photons: Option<f64>,
    pub seeds: usize,
    /// Mean over the seeds of the eventual Strehl minus the pyramid alone's.
    pub mean_difference: f64,
    /// Standard error of that mean: the differences' sample standard deviation over the square
    /// root of the seeds (NaN with one seed).
    pub standard_error: f64,
    pub worst_difference: f64,
    /// Seeds on which a guard acted.
    pub guarded_seeds: usize,
}

impl CellStats {
    /// Whether the mean is below `-LOSS_TOLERANCE` by more than two standard errors; `None` with
    /// one seed, which cannot tell (one run's difference carries the loop's sensitivity). With 5
    /// seeds a cell whose true mean is at the tolerance is flagged about 6 % of the time
    /// (Student's t with 4 degrees of freedom).
    pub fn loses(&self) -> Option<bool> {
        (self.seeds > 1).then(|| self.mean_difference + 2.0 * self.standard_error < -LOSS_TOLERANCE)
    }
}

/// A study's matrix, computed once: its multi-WFS runs, their statistics over the seeds and the
/// loop's sensitivity.
pub struct Matrix {
    pub cells: Vec<Cell>,
    pub stats: Vec<CellStats>,
    /// The loop's sensitivity at each D/r0 and pyramid photon level.
    pub sensitivity: Vec<Sensitivity>,
}

impl Matrix {
    pub fn of(study: &LoopStudy) -> Self {
        let cells = cells(study);
        Self {
            stats: cell_stats(&cells),
            sensitivity: sensitivity(study),
            cells,
        }
    }

    /// The loop's sensitivity at `d_over_r0` with `pyramid_photons` on the pyramid alone's
    /// detector (`None` without perturbed runs there).
    pub fn sensitivity_at(&self, d_over_r0: f64, pyramid_photons: Option<f64>) -> Option<f64> {
        self.sensitivity
            .iter()
            .find(|s| s.d_over_r0 == d_over_r0 && s.pyramid_photons == pyramid_photons)
            .map(|s| s.rms_difference)
    }
}

/// The statistics of every (configuration, photon level, D/r0) compared with the pyramid alone,
/// in the order of `cells`.
fn cell_stats(cells: &[Cell]) -> Vec<CellStats> {
    let mut stats: Vec<CellStats> = Vec::new();
    for c in cells.iter().filter(|c| c.single.is_some()) {
        let same = |config: &str, photons: PhotonLevel, d: f64| {
            config == c.config && photons == c.lantern_photons && d == c.d_over_r0
        };
        if stats.iter().any(|s| same(&s.config, s.lantern_photons, s.d_over_r0)) {
            continue;
        }
        let here: Vec<&Cell> = cells
            .iter()
            .filter(|o| o.single.is_some() && same(&o.config, o.lantern_photons, o.d_over_r0))
            .collect();
        let n = here.len();
        let differences: Vec<f64> = here.iter().map(|o| o.difference()).collect();
        let mean = differences.iter().sum::<f64>() / n as f64;
        let standard_error = if n > 1 {
            (differences.iter().map(|d| (d - mean).powi(2)).sum::<f64>() / (n - 1) as f64 / n as f64).sqrt()
        } else {
            f64::NAN
        };
        stats.push(CellStats {
            config: c.config.clone(),
            lantern_photons: c.lantern_photons,
            d_over_r0: c.d_over_r0,
            pyramid_photons: c.pyramid_photons,
            seeds: n,
            mean_difference: mean,
            standard_error,
            worst_difference: differences.iter().copied().fold(f64::INFINITY, f64::min),
            guarded_seeds: here.iter().filter(|o| o.guard_frames.any()).count(),
        });
    }
    stats
}

pub fn write_cell_csv(path: &Path, matrix: &Matrix) -> Result<(), CliError> {
    let mut csv = String::from(
        "config,lantern_photons,d_over_r0,seeds,mean_difference,standard_error,worst_difference,loop_sensitivity,guarded_seeds,loses\n",
    );
    for s in &matrix.stats {
        csv += &format!(
            "{},{},{},{},{:.6},{:.6},{:.6},{},{},{}\n",
            s.config,
            photons_label(s.lantern_photons),
            s.d_over_r0,
            s.seeds,
            s.mean_difference,
            s.standard_error,
            s.worst_difference,
            matrix
                .sensitivity_at(s.d_over_r0, s.pyramid_photons)
                .map_or(String::new(), |v| format!("{v:.6}")),
            s.guarded_seeds,
            s.loses().map_or(String::new(), |l| l.to_string()),
        );
    }
    std::fs::write(path, csv).map_err(|e| CliError::io(path, e))
}

/// The counts a reader checks first: the loop's sensitivity at each D/r0, the cells that lose
/// ([`CellStats::loses`]), the runs below the pyramid alone (beyond [`LOSS_TOLERANCE`], and
/// beyond it plus twice the sensitivity), and the runs where a guard acted (any guard on any
/// frame; the flux guard's permanent trips counted apart).
pub fn summary(matrix: &Matrix) -> serde_json::Value {
    let (cells, stats) = (&matrix.cells, &matrix.stats);
    let compared: Vec<&Cell> = cells.iter().filter(|c| c.single.is_some()).collect();
    let below = compared.iter().filter(|c| c.difference() < -LOSS_TOLERANCE).count();
    let below_sensitivity = compared
        .iter()
        .filter(|c| {
            matrix
                .sensitivity_at(c.d_over_r0, c.pyramid_photons)
                .is_some_and(|s| c.difference() < -(LOSS_TOLERANCE + 2.0 * s))
        })
        .count();
    let worst = compared.iter().map(|c| c.difference()).fold(f64::INFINITY, f64::min);
    json!({
        "runs": cells.len(),
        "compared_with_single": compared.len(),
        "below_single": below,
        "loss_tolerance": LOSS_TOLERANCE,
        "loop_sensitivity": matrix
            .sensitivity
            .iter()
            .map(|s| json!({"d_over_r0": s.d_over_r0, "pyramid_photons": s.pyramid_photons, "rms_difference": s.rms_difference}))
            .collect::<Vec<_>>(),
        "below_single_beyond_sensitivity": below_sensitivity,
        "cells": stats.len(),
        "cells_losing": stats.iter().filter(|s| s.loses() == Some(true)).count(),
        "losing": stats
            .iter()
            .filter(|s| s.loses() == Some(true))
            .map(|s| json!({
                "config": s.config,
                "lantern_photons": photons_label(s.lantern_photons),
                "d_over_r0": s.d_over_r0,
                "mean_difference": s.mean_difference,
                "standard_error": s.standard_error,
            }))
            .collect::<Vec<_>>(),
        "worst_difference": if worst.is_finite() { json!(worst) } else { json!(null) },
        "with_guard_trip": cells.iter().filter(|c| c.guard_frames.any()).count(),
        "with_flux_guard_trip": cells.iter().filter(|c| c.tripped_at.is_some()).count(),
    })
}

/// A panel per multi-WFS configuration: D/r0 across, photon levels down; each cell the mean
/// difference over the seeds, labelled with it, `L` where the cell loses ([`CellStats::loses`])
/// and `G k` where a guard acted in k seeds.
pub fn plot(path: &Path, scenario: &Scenario, configs: &[String], matrix: &Matrix) -> Result<(), CliError> {
    let d_values = &scenario.turbulence.d_over_r0;
    let (cells, stats) = (&matrix.cells, &matrix.stats);
    let mut levels: Vec<PhotonLevel> = Vec::new();
    for c in cells {
        if !levels.contains(&c.lantern_photons) {
            levels.push(c.lantern_photons);
        }
    }
    let panels: Vec<HeatPanel> = configs
        .iter()
        .filter(|c| c.as_str() != "single")
        .map(|config| {
            let mut values = Vec::new();
            let mut labels = Vec::new();
            for &level in &levels {
                for &d in d_values {
                    let here = stats
                        .iter()
                        .find(|s| &s.config == config && s.lantern_photons == level && s.d_over_r0 == d);
                    values.push(here.map_or(f64::NAN, |s| s.mean_difference));
                    labels.push(match here {
                        Some(s) => {
                            let mut label = format!("{:+.3}", s.mean_difference);
                            if s.loses() == Some(true) {
                                label += " L";
                            }
                            if s.guarded_seeds > 0 {
                                label += &format!(" G{}", s.guarded_seeds);
                            }
                            label
                        }
                        None => "-".into(),
                    });
                }
            }
            HeatPanel {
                title: config.clone(),
                x_label: format!("D/r0 at {:.0} nm", scenario.turbulence.r0_wavelength_m * 1e9),
                y_label: match scenario.lantern.photon_share {
                    Some(share) => format!("lantern photons / frame (its share {share} of the budget)"),
                    None => "lantern photons / frame".into(),
                },
                columns: d_values.iter().map(|d| format!("{d}")).collect(),
                rows: levels.iter().map(|&l| photons_label(l)).collect(),
                values,
                cell_labels: labels,
            }
        })
        .collect();
    if panels.is_empty() {
        return Ok(());
    }
    let seeds = cells
        .iter()
        .map(|c| c.seed)
        .collect::<std::collections::BTreeSet<_>>()
        .len();
    // Short enough for two panels' width: `L` and `G k` are spelled out in docs/closed-loop.md.
    let title = format!(
        "Eventual Strehl minus the pyramid alone's, mean of {seeds} seed(s); L: loses, G k: a guard in k seeds"
    );
    heat_panels(path, &title, &panels, 2, 0.01)
}
