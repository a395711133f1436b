//! Stage 3: wavefront reconstruction on the paper's test distribution (a uniform coefficient per
//! mode, rescaled to an RMS drawn from [0, 1] rad), for the ideal and the beam-propagated lantern.
//! The BPM lantern's network is the paper's (its training frames, flux-matched: the closed-loop
//! stage feeds it its normalised ports); the ideal lantern's, an extra of ours, trains on a
//! quarter as many frames.

use lantern_calib::TrainingSettings;
use lantern_model::PortFlux;
use lantern_model::gradient_retrieval::GradientSettings;
use lantern_model::model_file::load_model;
use serde_json::json;

use super::{Context, Section, figure};
use crate::cli_error::CliError;
use crate::commands::analyze::{LinearityArgs, MethodArgs, Methods, linearity, mixed_study, mode_names, plot_mixed};
use crate::commands::nn::{TrainArgs, train};
use crate::commands::recon::GsArgs;

/// The ideal lantern's network trains on this fraction of the job's training frames.
const IDEAL_NETWORK_SHARE: usize = 4;

pub fn run(ctx: &Context) -> Result<Section, CliError> {
    let mut rows = String::from("| lantern | method | residual RMS over [0, 1] rad input (rad) |\n|---|---|---|\n");
    let mut summary = serde_json::Map::new();
    let mut figures = String::new();
    let mut rows_nn = String::from(
        "| lantern | training frames | residual RMS on the test frames (rad) | per coefficient (rad) | epochs |\n|---|---|---|---|---|\n",
    );
    for (label, file, png) in [
        ("ideal", "lantern_model.npz", "mixed_ideal.png"),
        ("BPM", "bpm_lantern_model.npz", "mixed_bpm.png"),
    ] {
        let model = load_model(&ctx.file(file))?;
        let samples = match label {
            "ideal" => ctx.nn_samples.div_ceil(IDEAL_NETWORK_SHARE),
            _ => ctx.nn_samples,
        };
        let training = TrainArgs {
            model: ctx.file(file),
            out: ctx.file(&format!("nn_{label}.npz")),
            samples,
            test_samples: samples.div_ceil(4),
            max_rms_rad: 1.0,
            hidden: TrainingSettings::default().hidden,
            epochs: ctx.nn_epochs,
            batch_size: TrainingSettings::default().batch_size,
            lr: TrainingSettings::default().learning_rate,
            final_lr: TrainingSettings::default().final_learning_rate,
            weight_decay: TrainingSettings::default().weight_decay,
            seed: ctx.seed,
            // The BPM lantern's network drives the closed-loop stage, which feeds it the ports
            // scaled to the flat flux: it is trained on them so.
            flux_matched: label == "BPM",
            // The paper's loop is noise free.
            photons: None,
        };
        let trained = train(&model, &training)?;
        let m = model.n_modes() as f64;
        rows_nn += &format!(
            "| {label} | {} | {:.3e} | {:.3e} | {} |\n",
            samples,
            trained.test_rms_rad,
            trained.test_rms_rad / m.sqrt(),
            trained.history.len()
        );
        summary.insert(format!("{label}/nn_test_rms_rad"), json!(trained.test_rms_rad));
        figures += &figure(
            &format!("{label} network training"),
            &format!("nn_{label}.loss.png"),
            &format!(
                "The {label} lantern's network: training and test loss over its epochs; its test RMSE is {:.3e} rad, the paper's 9.19e-2 rad.",
                trained.test_rms_rad
            ),
        );
        let methods = Methods {
            starts: GradientSettings::default().extra_starts,
            twin_image: true,
            seed: ctx.seed,
            network: Some(&trained.network),
            gradient_from_network: true,
            gs: GsArgs::default(),
            flux: PortFlux::Absolute,
            noise_photons: None,
        };
        let study = mixed_study(&model, ctx.recon_samples, 1.0, 10, methods)?;
        plot_mixed(&ctx.file(png), &study)?;
        let csv = ctx.file(&png.replace(".png", ".csv"));
        std::fs::write(&csv, &study.csv).map_err(|e| CliError::io(&csv, e))?;
        for (method, rms) in &study.overall {
            rows += &format!("| {label} | {method} | {rms:.3e} |\n");
            summary.insert(format!("{label}/{method}"), json!(rms));
        }
        let (best, best_rms) = study
            .overall
            .iter()
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .map_or(("none", f64::NAN), |(m, r)| (m.as_str(), *r));
        // The paper's order: the linearity curves, then the error on mixed modes.
        let mixed_figure = figure(
            &format!("{label} lantern"),
            png,
            &format!(
                "Residual RMS against the RMS of random 9-mode mixtures on the {label} lantern, as the paper's reconstruction-error figure, where the network does best of its three; here the best is {best} ({best_rms:.3e} rad overall)."
            ),
        );
        let sweep = LinearityArgs {
            model: ctx.file(file),
            out: ctx.file(&format!("linearity_{label}")),
            steps: 21,
            max_rad: 1.0,
            methods: MethodArgs {
                starts: GradientSettings::default().extra_starts,
                seed: ctx.seed,
                net: None,
                gs: GsArgs::default(),
            },
        };
        linearity(
            &model,
            &mode_names(&sweep.model, model.n_modes()),
            &sweep,
            Some(&trained.network),
        )?;
        for (method, title, paper) in [
            (
                "linear",
                "linear",
                "The paper's linear-reconstructor figure shows the same sweep",
            ),
            (
                "nn",
                "neural network",
                "The paper finds the network's cross-talk notably lower than the linear reconstructor's",
            ),
            (
                "gs",
                "Gerchberg-Saxton",
                "The paper finds little cross-talk and wide ranges, less linear at higher spatial order",
            ),
            ("gradient", "gradient", "The paper has no gradient reconstructor"),
        ] {
            figures += &figure(
                &format!("{label} linearity, {title}"),
                &format!("linearity_{label}/linearity_{method}.png"),
                &format!(
                    "Each mode injected alone from -1 to 1 rad on the {label} lantern and recovered by the {title} reconstructor (bold: the injected mode). {paper}."
                ),
            );
        }
        figures += &mixed_figure;
    }
    let gs = GsArgs::default().settings();
    let markdown = format!(
        "{} random mixtures of the 9 modes, noise free. `linear`: push-pull interaction matrix \
         (0.01 rad), SVD pseudo-inverse; `nn`: the paper's network (N -> 2000 -> 100 -> 9, ReLU, Adam) \
         trained on frames of the same draw and tested on a quarter as many others (the paper: 48,000 and 12,000; the ideal lantern's network, ours, a quarter as many; the BPM lantern's network reads each frame scaled to the flat model's total flux, as the closed-loop stage feeds it); `gs`: Gerchberg-Saxton on the collapsed model, started from the linear estimate, Anderson-accelerated to the plain iteration's fixed point (a step below {:e} rad, at most {} iterations); `gradient`: Levenberg-Marquardt on the exact Jacobian from the \
         network's estimate and {} seeded extra starts (tried while the misfit is not yet zero), the best misfit kept.\n\n{rows}\nThe network on its own test set (the paper measured an RMSE of \
         9.19e-2 rad):\n\n{rows_nn}\n{figures}\
         Tables: `mixed_ideal.csv`, `mixed_bpm.csv` (residual RMS per bin of input RMS); linearity sweeps \
         (each mode alone from -1 to 1 rad; bold: the injected mode) in `linearity_ideal/`, `linearity_BPM/`.\n",
        ctx.recon_samples,
        gs.tolerance_rad,
        gs.max_iterations,
        GradientSettings::default().extra_starts
    );
    Ok(Section {
        title: "Reconstruction".into(),
        markdown,
        summary: serde_json::Value::Object(summary),
    })
}
