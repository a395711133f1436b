//! Stage 6: lantern design (the paper's future work). The shipped optimised design
//! (`examples/design-19port-best.toml`, the output of the full study `lantern design optimize
//! --config examples/design-19port.toml`) verified against the paper's lantern on the full level
//! (the job's BPM grid) and in the closed loop (the loop stage's scenario, each lantern with the
//! gradient reconstructor); then a short search of the same study on its fast level, to show the
//! optimiser at work.

use lantern_design::{DesignConfig, LanternDesign};
use lantern_loop::Scenario;
use lantern_model::lantern_geometry::LanternGeometry;
use lantern_model::model_file::load_model;
use serde_json::json;

use super::{Context, Section, figure};
use crate::cli_error::CliError;
use crate::commands::closed_loop::{LoopNetworks, study as loop_study};
use crate::commands::design::{compare_at_full, figures_json, optimize};

/// The study, as shipped in `examples/`.
const STUDY: &str = include_str!("../../examples/design-19port.toml");
/// Its best design on the converged levels, as shipped.
const SHIPPED: &str = include_str!("../../examples/design-19port-best.toml");
/// Iterations of the short search (the full study runs the study's `[search] iterations`).
const SHORT_SEARCH_ITERATIONS: u64 = 6;
/// The reconstructor both lanterns run in the closed loop: it needs no training.
const LOOP_RECONSTRUCTOR: &str = "gradient";
/// Photons a frame on the lantern in the design's loop: few enough that its Cramer-Rao bound
/// shows (noise free, both lanterns correct the NCPA to the same Strehl).
const LOOP_PHOTONS: f64 = 200.0;

/// How the report names the two lanterns.
fn lantern_label(design: &str) -> &'static str {
    if design == "paper" {
        "paper's lantern"
    } else {
        "shipped design"
    }
}

pub fn run(ctx: &Context) -> Result<Section, CliError> {
    let mut config = DesignConfig::from_toml(STUDY, "examples/design-19port.toml")?;
    let shipped = LanternDesign::from_toml(SHIPPED, "examples/design-19port-best.toml")?;
    config.fidelity.full = lantern_design::Fidelity::from_settings(&ctx.bpm);
    let dir = ctx.file("design");

    // The shipped design against the paper's lantern on the full level. The study's paper design
    // is the BPM stage's lantern on the same grid, whose model is reused when the two agree to
    // rounding (their files differ in the last digits, and so in their cache keys).
    let bpm_stage = LanternGeometry::from_toml(super::bpm_stage::PAPER_GEOMETRY, "examples/paper-19port.toml")?;
    let reused = config.design.geometry()?.same_lantern(&bpm_stage, 1e-9)
        && config.design.f_number == lantern_model::Injection::default().f_number
        && config.pupil_pixels == lantern_model::Injection::default().pupil_pixels
        && config.design.sensed_nolls == super::bpm_stage::SENSED_NOLLS;
    let paper_model = if reused {
        Some(load_model(&ctx.file("bpm_lantern_model.npz"))?)
    } else {
        None
    };
    let verified = compare_at_full(&config, &shipped, paper_model, &dir, ctx.cache_dir.as_deref())?;
    let full = json!({
        "paper": figures_json(&verified.study, &verified.paper),
        "best": figures_json(&verified.study, &verified.best),
    });
    let cell = |design: &str, key: &str| full[design][key].as_f64().unwrap_or(f64::NAN);
    let mut table = String::from(
        "| design | CRB (rad) | throughput | range residual (rad) | condition number |\n|---|---|---|---|---|\n",
    );
    for design in ["paper", "best"] {
        table += &format!(
            "| {} | {:.4e} | {:.4} | {:.3e} | {:.2} |\n",
            lantern_label(design),
            cell(design, "crb_rad"),
            cell(design, "throughput"),
            cell(design, "range_rms_rad"),
            cell(design, "condition_number"),
        );
    }
    let gain = cell("paper", "crb_rad") / cell("best", "crb_rad");

    // Both lanterns in the closed loop, the same turbulence for each.
    let mut scenario = Scenario::default();
    scenario.control.frames = ctx.loop_frames;
    scenario.turbulence.d_over_r0 = ctx.loop_dr0.clone();
    scenario.validate()?;
    let configs = vec![LOOP_RECONSTRUCTOR.to_string()];
    let mut loop_rows = String::new();
    let mut loop_summary = serde_json::Map::new();
    let mut eventual = Vec::new();
    for (name, model) in [("paper", verified.paper_model), ("best", verified.best_model)] {
        let result = loop_study(
            &scenario,
            model,
            LoopNetworks::default(),
            &configs,
            &[ctx.seed],
            &[Some(LOOP_PHOTONS)],
            false,
        )?;
        let strehls: Vec<f64> = scenario
            .turbulence
            .d_over_r0
            .iter()
            .map(|&d| result.eventual(LOOP_RECONSTRUCTOR, d).unwrap_or(f64::NAN))
            .collect();
        let notes: Vec<String> = scenario
            .turbulence
            .d_over_r0
            .iter()
            .filter_map(|&d| {
                result
                    .guard_note(LOOP_RECONSTRUCTOR, d)
                    .map(|n| format!("{} at D/r0 = {d}: {n}", lantern_label(name)))
            })
            .collect();
        loop_summary.insert(name.into(), json!({"eventual_strehl": strehls, "guards": notes}));
        eventual.push((strehls, notes));
    }
    for (i, &d) in scenario.turbulence.d_over_r0.iter().enumerate() {
        let (paper, best) = (eventual[0].0[i], eventual[1].0[i]);
        loop_rows += &format!("| {d} | {paper:.3} | {best:.3} | {:+.3} |\n", best - paper);
    }
    let guards: Vec<String> = eventual.iter().flat_map(|(_, notes)| notes.clone()).collect();
    let guard_line = if guards.is_empty() {
        "No guard acted.".to_string()
    } else {
        format!("Guards that acted: {}.", guards.join("; "))
    };

    // The short search.
    let study_iterations = format!(
        "{} iterations, then {} of the refinement",
        config.search.iterations, config.refine.iterations
    );
    config.refine.iterations = ctx.design_refine_iterations.unwrap_or(0);
    if let Some(fast) = ctx.design_fast {
        config.fidelity.fast = fast;
    }
    let search_dir = dir.join("search");
    let iterations = ctx.design_iterations.unwrap_or(SHORT_SEARCH_ITERATIONS);
    let report = optimize(
        &config,
        &search_dir,
        false,
        Some(iterations),
        false,
        false,
        ctx.cache_dir.as_deref(),
    )?;
    let fast_cell = |design: &str, key: &str| report[design]["fast"][key].as_f64().unwrap_or(f64::NAN);
    let fast_gain = fast_cell("paper", "crb_rad") / fast_cell("best", "crb_rad");
    let parameters: Vec<String> = report["best_parameters"]
        .as_object()
        .map(|m| {
            m.iter()
                .map(|(k, v)| format!("{k} = {:.5}", v.as_f64().unwrap_or(f64::NAN)))
                .collect()
        })
        .unwrap_or_default();

    let markdown = format!(
        "The shipped design (`examples/design-19port-best.toml`: `lantern design optimize --config \
         examples/design-19port.toml`, the full study, docs/design.md) against the paper's lantern on the full level \
         ({full_level}), at {photons:.0e} photons per frame (the quantum limit of the 9 modes is {quantum:.3e} rad):\n\n\
         {table}\nCRB gain of the shipped design over the paper's lantern: **{gain:.2}x** (the goal is 2x at equal or higher \
         throughput).\n\n\
         In the closed loop (the loop stage's scenario and turbulence, {frames} frames, the `{LOOP_RECONSTRUCTOR}` \
         reconstructor on each lantern's full-level model, {LOOP_PHOTONS} photons a frame on the lantern, where its \
         Cramer-Rao bound shows), eventual Strehl:\n\n\
         | D/r0 at {r0_nm:.0} nm | paper's lantern | shipped design | difference |\n|---|---|---|---|\n{loop_rows}\n{guard_line}\n\n\
         A short search of the same study ({iterations} iterations of {method:?}, {evaluations} evaluations on its fast \
         level, {fast}, {seconds:.0} s; {refine}; the full study: {study_iterations}): its best, {best}, lowers the fast \
         level's CRB {fast_gain:.2}x.\n\n\
         {figures}Files: `design/paper_full_model.npz`, `design/best_full_model.npz` (the two lanterns on the full level, \
         for `lantern loop --model`), `design/search/` (the search's `report.json`, `evaluations.csv`, `best.toml`, \
         `best_design.toml`).\n",
        full_level = config.fidelity.full.describe(),
        photons = config.merit.photons,
        quantum = report["quantum_limit_rad"].as_f64().unwrap_or(f64::NAN),
        frames = scenario.control.frames,
        r0_nm = scenario.turbulence.r0_wavelength_m * 1e9,
        method = config.search.method,
        evaluations = report["search"]["evaluations"],
        fast = config.fidelity.fast.describe(),
        seconds = report["search"]["seconds"].as_f64().unwrap_or(f64::NAN),
        refine = match config.refine.iterations {
            0 => "no refinement".to_string(),
            n => format!("then {n} iterations of the refinement level"),
        },
        best = parameters.join(", "),
        figures = [
            figure(
                "convergence",
                "design/search/convergence.png",
                "The short search's objective at each evaluation on the fast level, the best so far and the paper's lantern (the paper does not optimise its lantern).",
            ),
            figure(
                "layouts",
                "design/search/layouts.png",
                "The paper's lantern beside the short search's best: where the cores sit and how large they are.",
            ),
        ]
        .concat(),
    );
    Ok(Section {
        title: "Lantern design".into(),
        markdown,
        summary: json!({"paper": {"full": full["paper"]}, "best": {"full": full["best"]}, "crb_ratio_full": gain,
            "loop": loop_summary, "search": {"evaluations": report["search"]["evaluations"], "crb_ratio_fast": fast_gain,
            "best_parameters": report["best_parameters"]}}),
    })
}
