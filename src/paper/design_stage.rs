//! Stage 6: lantern design (the paper's future work). The shipped study
//! (`examples/design-19port.toml`) searched on its fast model from the paper's lantern, the
//! paper's and the best design verified with the BPM on the paper's grid (the job's grid).

use lantern_design::{DesignConfig, Fidelity};
use serde_json::json;

use super::{Context, Section, figure};
use crate::cli_error::CliError;
use crate::commands::design::optimize;

/// The study, as shipped in `examples/`.
const STUDY: &str = include_str!("../../examples/design-19port.toml");

pub fn run(ctx: &Context) -> Result<Section, CliError> {
    let mut config = DesignConfig::from_toml(STUDY, "examples/design-19port.toml")?;
    if let Some(fast) = ctx.design_fast {
        config.fidelity.fast = fast;
    }
    if let Some(n) = ctx.design_refine_iterations {
        config.refine.iterations = n;
    }
    config.fidelity.full = Fidelity::from_settings(&ctx.bpm);
    let dir = ctx.file("design");
    let report = optimize(
        &config,
        &dir,
        false,
        ctx.design_iterations,
        true,
        false,
        ctx.cache_dir.as_deref(),
    )?;
    let cell = |design: &str, level: &str, key: &str| report[design][level][key].as_f64().unwrap_or(f64::NAN);
    let mut table = String::from(
        "| design, level | CRB (rad) | throughput | range residual (rad) | condition number | objective |\n|---|---|---|---|---|---|\n",
    );
    for design in ["paper", "best"] {
        for level in ["fast", "refine", "full"] {
            if report[design][level].is_null() {
                continue;
            }
            table += &format!(
                "| {design}, {level} | {:.4e} | {:.4} | {:.3e} | {:.2} | {:.3} |\n",
                cell(design, level, "crb_rad"),
                cell(design, level, "throughput"),
                cell(design, level, "range_rms_rad"),
                cell(design, level, "condition_number"),
                cell(design, level, "objective"),
            );
        }
    }
    let ratio = cell("paper", "full", "crb_rad") / cell("best", "full", "crb_rad");
    let parameters: Vec<String> = report["best_parameters"]
        .as_object()
        .map(|m| m.iter().map(|(k, v)| format!("{k} = {v}")).collect())
        .unwrap_or_default();
    let markdown = format!(
        "Search: {method:?}, {evaluations} evaluations on the fast model ({fast}), {seconds:.0} s; then a refinement of \
         {refine_evaluations} evaluations ({refine}); free: {free}. \
         Figures at {photons:.0e} photons per frame; the quantum limit of the 9 modes is {quantum:.3e} rad.\n\n\
         {table}\nBest design: {best}. CRB of the paper's lantern over the best one's on the full model: \
         **{ratio:.2}x** (the target is 2x at equal or higher throughput).\n\n\
         {figures}Files: `design/best.toml` (for `lantern bpm`), `design/best_design.toml`, `design/report.json`, \
         `design/evaluations.csv`.\n",
        method = config.search.method,
        evaluations = report["search"]["evaluations"],
        fast = config.fidelity.fast.describe(),
        seconds = report["search"]["seconds"].as_f64().unwrap_or(f64::NAN),
        refine_evaluations = report["refine"]["stats"]["evaluations"].as_u64().unwrap_or(0),
        refine = report["refine"]["fidelity"].as_str().unwrap_or("none"),
        free = config
            .free
            .iter()
            .map(|f| format!("{} in [{}, {}]", f.parameter, f.min, f.max))
            .collect::<Vec<_>>()
            .join(", "),
        photons = config.merit.photons,
        quantum = report["quantum_limit_rad"].as_f64().unwrap_or(f64::NAN),
        best = parameters.join(", "),
        figures = [
            figure(
                "convergence",
                "design/convergence.png",
                "The objective of each evaluation of the search and the best so far (the paper does not optimise its lantern).",
            ),
            figure(
                "layouts",
                "design/layouts.png",
                "The paper's lantern beside the best design: where the cores sit and how large they are.",
            ),
        ]
        .concat(),
    );
    Ok(Section {
        title: "Lantern design".into(),
        markdown,
        summary: json!({"paper": report["paper"], "best": report["best"], "best_parameters": report["best_parameters"],
            "crb_ratio_full": ratio, "evaluations": report["search"]["evaluations"]}),
    })
}
