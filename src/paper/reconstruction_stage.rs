//! Stage 3: wavefront reconstruction on the paper's test distribution (a uniform coefficient per
//! mode, rescaled to an RMS drawn from [0, 1] rad), for the ideal and the beam-propagated lantern.

use lantern_model::gradient_retrieval::GradientSettings;
use lantern_model::model_file::load_model;
use serde_json::json;

use super::{Context, Section};
use crate::cli_error::CliError;
use crate::commands::analyze::{LinearityArgs, linearity, mixed_study, mode_names, plot_mixed};

pub fn run(ctx: &Context) -> Result<Section, CliError> {
    let mut rows = String::from("| lantern | method | residual RMS over [0, 1] rad input (rad) |\n|---|---|---|\n");
    let mut summary = serde_json::Map::new();
    let mut figures = String::new();
    for (label, file, png) in [
        ("ideal", "lantern_model.npz", "mixed_ideal.png"),
        ("BPM", "bpm_lantern_model.npz", "mixed_bpm.png"),
    ] {
        let model = load_model(&ctx.file(file))?;
        let study = mixed_study(
            &model,
            ctx.recon_samples,
            1.0,
            10,
            GradientSettings::default().extra_starts,
            ctx.seed,
        )?;
        plot_mixed(&ctx.file(png), &study)?;
        let csv = ctx.file(&png.replace(".png", ".csv"));
        std::fs::write(&csv, &study.csv).map_err(|e| CliError::io(&csv, e))?;
        for (method, rms) in &study.overall {
            rows += &format!("| {label} | {method} | {rms:.3e} |\n");
            summary.insert(format!("{label}/{method}"), json!(rms));
        }
        figures += &format!("![{label} lantern]({png})\n\n");
        let sweep = LinearityArgs {
            model: ctx.file(file),
            out: ctx.file(&format!("linearity_{label}")),
            steps: 21,
            max_rad: 1.0,
            starts: GradientSettings::default().extra_starts,
            seed: ctx.seed,
        };
        linearity(&model, &mode_names(&sweep.model, model.n_modes()), &sweep)?;
        figures += &format!(
            "![{label} linearity, linear](linearity_{label}/linearity_linear.png)\n\n![{label} linearity, Gerchberg-Saxton](linearity_{label}/linearity_gs.png)\n\n![{label} linearity, gradient](linearity_{label}/linearity_gradient.png)\n\n"
        );
    }
    let markdown = format!(
        "{} random mixtures of the 9 modes, noise free. `linear`: push-pull interaction matrix \
         (0.01 rad), SVD pseudo-inverse; `gs`: Gerchberg-Saxton on the collapsed model (100 iterations, from flat); `gradient`: Levenberg-Marquardt on the exact Jacobian from the \
         linear estimate and {} seeded extra starts (tried while the misfit is not yet zero), the best misfit kept.\n\n{rows}\n{figures}\
         Tables: `mixed_ideal.csv`, `mixed_bpm.csv` (residual RMS per bin of input RMS); linearity sweeps \
         (each mode alone from -1 to 1 rad; bold: the injected mode) in `linearity_ideal/`, `linearity_BPM/`.\n",
        ctx.recon_samples,
        GradientSettings::default().extra_starts
    );
    Ok(Section {
        title: "Reconstruction".into(),
        markdown,
        summary: serde_json::Value::Object(summary),
    })
}
