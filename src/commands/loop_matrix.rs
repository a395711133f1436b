//! The loop matrix: each multi-WFS configuration's eventual Strehl against the pyramid alone's on
//! the same turbulence and photon draws, for every seed, lantern photon level and D/r0, with the
//! frames on which the lantern's guards set it aside; `matrix.csv`, the heat map `matrix.png` and the
//! counts in `summary.json`.

use std::path::Path;

use lantern_loop::{Scenario, eventual_strehl};
use serde_json::json;

use super::closed_loop::{LoopStudy, PhotonLevel, photons_label};
use crate::cli_error::CliError;
use crate::plot::{HeatPanel, heat_panels};

/// How far below the pyramid alone a multi-WFS configuration may end and still count as not
/// losing (the eventual Strehl's noise between configurations on one realisation).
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
pub fn cells(study: &LoopStudy) -> Vec<Cell> {
    let eventual = |r: &super::closed_loop::RunSummary| eventual_strehl(&r.run.strehl);
    study
        .runs
        .iter()
        .filter(|r| r.config != "single")
        .map(|r| Cell {
            config: r.config.clone(),
            seed: r.seed,
            lantern_photons: r.lantern_photons,
            d_over_r0: r.d_over_r0,
            eventual: eventual(r),
            single: study
                .runs
                .iter()
                .find(|s| {
                    s.config == "single"
                        && s.seed == r.seed
                        && s.lantern_photons == r.lantern_photons
                        && s.d_over_r0 == r.d_over_r0
                })
                .map(eventual),
            tripped_at: r.run.lantern_tripped_at,
            guard_frames: r.run.guard_frames,
        })
        .collect()
}

pub fn write_csv(path: &Path, cells: &[Cell]) -> Result<(), CliError> {
    let mut csv = String::from(
        "config,seed,lantern_photons,d_over_r0,eventual_strehl,single_eventual_strehl,difference,lantern_tripped_at,flux_guard_frames,range_guard_frames,misfit_guard_frames\n",
    );
    for c in cells {
        csv += &format!(
            "{},{},{},{},{:.6},{},{},{},{},{},{}\n",
            c.config,
            c.seed,
            photons_label(c.lantern_photons),
            c.d_over_r0,
            c.eventual,
            c.single.map_or(String::new(), |s| format!("{s:.6}")),
            c.single.map_or(String::new(), |_| format!("{:.6}", c.difference())),
            c.tripped_at.map_or(String::new(), |f| f.to_string()),
            c.guard_frames.flux,
            c.guard_frames.range,
            c.guard_frames.misfit,
        );
    }
    std::fs::write(path, csv).map_err(|e| CliError::io(path, e))
}

/// The counts a reader checks first: cells below the pyramid alone (beyond [`LOSS_TOLERANCE`])
/// and cells where a guard acted (any guard on any frame; the flux guard's permanent trips
/// counted apart).
pub fn summary(cells: &[Cell]) -> serde_json::Value {
    let compared: Vec<&Cell> = cells.iter().filter(|c| c.single.is_some()).collect();
    let below = compared.iter().filter(|c| c.difference() < -LOSS_TOLERANCE).count();
    let worst = compared.iter().map(|c| c.difference()).fold(f64::INFINITY, f64::min);
    json!({
        "cells": cells.len(),
        "compared_with_single": compared.len(),
        "below_single": below,
        "loss_tolerance": LOSS_TOLERANCE,
        "worst_difference": if worst.is_finite() { json!(worst) } else { json!(null) },
        "with_guard_trip": cells.iter().filter(|c| c.guard_frames.any()).count(),
        "with_flux_guard_trip": cells.iter().filter(|c| c.tripped_at.is_some()).count(),
    })
}

/// A panel per multi-WFS configuration: D/r0 across, photon levels down; each cell the worst
/// difference over the seeds, labelled with it and `G k` where a guard acted in k seeds.
pub fn plot(path: &Path, scenario: &Scenario, configs: &[String], cells: &[Cell]) -> Result<(), CliError> {
    let d_values = &scenario.turbulence.d_over_r0;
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
                    let here: Vec<&Cell> = cells
                        .iter()
                        .filter(|c| &c.config == config && c.lantern_photons == level && c.d_over_r0 == d)
                        .collect();
                    let worst = here.iter().map(|c| c.difference()).fold(f64::INFINITY, f64::min);
                    let trips = here.iter().filter(|c| c.guard_frames.any()).count();
                    let worst = if worst.is_finite() { worst } else { f64::NAN };
                    values.push(worst);
                    let mut label = if worst.is_finite() {
                        format!("{worst:+.3}")
                    } else {
                        "-".into()
                    };
                    if trips > 0 {
                        label += &format!(" G{trips}");
                    }
                    labels.push(label);
                }
            }
            HeatPanel {
                title: config.clone(),
                x_label: format!("D/r0 at {:.0} nm", scenario.turbulence.r0_wavelength_m * 1e9),
                y_label: "lantern photons / frame".into(),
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
    let title =
        format!("Eventual Strehl minus the pyramid alone's, worst of {seeds} seed(s); G k: a guard acted in k seeds");
    heat_panels(path, &title, &panels, 2, 0.01)
}
