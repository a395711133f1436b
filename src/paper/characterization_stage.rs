//! Stage 4: characterization (the paper's section 3.4) on the ideal lantern sensing Noll 2..19:
//! plan (2 N^2 probes of 1 rad RMS) -> simulated bench (0.1 % read noise) -> fit, the fitted
//! lantern's intensities against the truth's, and the solver study at one trial.

use lantern_calib::characterization::row_aligned_error;
use lantern_calib::fitting_basis::FittingBasis;
use lantern_calib::probe_plan::ProbePlan;
use lantern_calib::simulation::{BenchNoise, simulate_intensities};
use lantern_calib::{ProbeSet, SolveOptions, characterize};
use lantern_model::Injection;
use lantern_model::model_file::save_model;
use serde_json::json;

use super::{Context, Section};
use crate::cli_error::CliError;
use crate::commands::calib::{study, study_table, write_fit};
use crate::commands::model::build_ideal;

const STROKE_RAD: f64 = 1.0;
const READ_NOISE: f64 = 1e-3;

pub fn run(ctx: &Context) -> Result<Section, CliError> {
    let dir = ctx.file("characterization");
    std::fs::create_dir_all(&dir).map_err(|e| CliError::io(&dir, e))?;
    let lantern = build_ideal(Injection::default(), 18, ctx.seed)?.model;
    let n = lantern.n_ports();
    let basis = FittingBasis::new("ideal lantern", &lantern, STROKE_RAD)?;
    let plan = ProbePlan::new("ideal lantern", &lantern, &basis, 2 * n * n, STROKE_RAD, ctx.seed)?;
    let noise = BenchNoise {
        read_noise: READ_NOISE,
        photons: None,
        seed: ctx.seed,
    };
    let y = simulate_intensities(&lantern, &plan.commands, noise)?;
    let probes = ProbeSet::new("simulated bench", n, plan.fields.clone(), y)?;
    let fit = characterize("simulated bench", &probes, SolveOptions::default())?;
    write_fit(&dir.join("A.npy"), &fit)?;
    let error = row_aligned_error(&fit.propagation, &basis.propagation_of(&lantern), n);
    let fitted = lantern_model::LanternModel::new(
        lantern.pupil_pixels(),
        lantern.pupil_amplitude().to_vec(),
        lantern.modes().to_vec(),
        basis.projector(&lantern)?,
        fit.propagation.clone(),
        lantern.wavelength_m(),
    )?;
    save_model(&fitted, &dir.join("fitted_lantern.npz"))?;
    // Intensity prediction on new aberrations of the plan's stroke.
    let test = ProbePlan::new("ideal lantern", &lantern, &basis, n * n, STROKE_RAD, ctx.seed + 1)?;
    let queries = &test.commands[n * lantern.n_modes()..];
    let (truth, predicted) = (lantern.intensities_batch(queries), fitted.intensities_batch(queries));
    let rms = |v: &[f64]| (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt();
    let misfit: Vec<f64> = truth.iter().zip(&predicted).map(|(t, p)| t - p).collect();
    let relative_intensity_error = rms(&misfit) / rms(&truth);
    let ports = ctx.calib_study_ports;
    let rows = study(&dir, ports, 1, ctx.seed)?;
    let markdown = format!(
        "The ideal lantern sensing Noll 2..19; fitting basis: push-pull interaction matrix (0.01 rad), the 18 SVD \
         screens at {STROKE_RAD} rad RMS plus flat (condition number {:.0}). {} probes ({n} basis, the rest random \
         screens of {STROKE_RAD} rad RMS), {READ_NOISE} read noise; `lifted` start + maximum-likelihood refinement.\n\n\
         | quantity | value |\n|---|---|\n| error of A (row phases aligned) | {error:.2e} |\n\
         | predicted relative uncertainty | {:.2e} |\n| relative RMS intensity error on {} new screens | {relative_intensity_error:.2e} |\n\n\
         Solver study (random {ports}-port problems, one trial; `lantern calib study` for more):\n\n{}\n\
         ![error against read noise](characterization/study_noise.png)\n\n![error against probes](characterization/study_probes.png)\n\n\
         Files: `characterization/A.npy`, `A_sigma.npy`, `A.json`, `fitted_lantern.npz`, `study.csv`, `study_noise.png`, `study_probes.png`.\n",
        basis.condition_number,
        plan.len(),
        fit.sigma.iter().map(|s| s * s).sum::<f64>().sqrt()
            / fit.propagation.iter().map(|z| z.norm_sqr()).sum::<f64>().sqrt(),
        test.len() - n,
        study_table(&rows)
    );
    Ok(Section {
        title: "Characterization".into(),
        markdown,
        summary: json!({
            "error_of_A": error,
            "relative_intensity_error": relative_intensity_error,
            "probes": plan.len(),
            "read_noise": READ_NOISE,
        }),
    })
}
