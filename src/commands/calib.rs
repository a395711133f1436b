//! `lantern calib solve | plan | simulate | fit | study`: characterization of a lantern's
//! propagation matrix from intensity-only probes (the paper's section 3.4). Every input is
//! validated before anything is written.

use std::path::{Path, PathBuf};

use clap::Subcommand;
use lantern_calib::characterization::study::{StudyRow, run_study};
use lantern_calib::fitting_basis::FittingBasis;
use lantern_calib::probe_plan::ProbePlan;
use lantern_calib::simulation::{BenchNoise, simulate_intensities};
use lantern_calib::{Characterization, Method, ProbeSet, SolveOptions, characterize};
use lantern_model::array_io::{Array, read_npy, write_npy};
use lantern_model::model_file::{load_model, save_model};
use lantern_model::{C64, LanternModel};
use serde_json::json;

use crate::cli_error::CliError;
use crate::plot::{LineAxes, Series, line_plot};

/// Names of the files of a plan folder.
const PLAN_JSON: &str = "plan.json";
const COMMANDS: &str = "commands.npy";
const FIELDS: &str = "fields.npy";
const BASIS: &str = "basis.npz";

#[derive(Subcommand)]
pub enum CalibCommand {
    /// Fit A complex128 [N, N] to probe fields F complex128 [Q, N] and intensities Y float64 [Q, N].
    Solve {
        #[arg(long)]
        fields: PathBuf,
        #[arg(long)]
        intensities: PathBuf,
        /// Output A (.npy); its uncertainty goes to <stem>_sigma.npy, a summary to <stem>.json.
        #[arg(long)]
        out: PathBuf,
        #[command(flatten)]
        solver: SolverArgs,
    },
    /// A probe plan on a model: N basis probes then random queries (commands, fields, basis).
    Plan {
        /// Lantern model (.npz) of the optics, with at least N - 1 modes (Noll 2..N first).
        #[arg(long)]
        model: PathBuf,
        /// Probes in all, N basis probes included (at least N^2).
        #[arg(long)]
        queries: usize,
        /// RMS of the query screens and of the basis screens (rad).
        #[arg(long, default_value_t = 1.0)]
        stroke_rad: f64,
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Output folder: commands.npy float64 [Q, M], fields.npy complex128 [Q, N], plan.json, basis.npz.
        #[arg(long)]
        out: PathBuf,
    },
    /// Intensities float64 [Q, N] of a plan's commands through a lantern model, with bench noise.
    Simulate {
        #[arg(long)]
        plan: PathBuf,
        #[arg(long)]
        lantern: PathBuf,
        /// Gaussian read noise, a fraction of the mean intensity.
        #[arg(long, default_value_t = 0.0)]
        read_noise: f64,
        /// Photons per unit intensity (Poisson shot noise), if set.
        #[arg(long)]
        photons: Option<f64>,
        #[arg(long, default_value_t = 1)]
        seed: u64,
        #[arg(long)]
        out: PathBuf,
    },
    /// Fit A to a plan's intensities; optionally write the fitted lantern as a model file.
    Fit {
        #[arg(long)]
        plan: PathBuf,
        #[arg(long)]
        intensities: PathBuf,
        #[arg(long)]
        out: PathBuf,
        /// The fitted lantern (.npz), for any reconstructor.
        #[arg(long)]
        model_out: Option<PathBuf>,
        #[command(flatten)]
        solver: SolverArgs,
    },
    /// Error of every solver against read noise and number of probes on random problems.
    Study {
        #[arg(long)]
        out: PathBuf,
        #[arg(long, default_value_t = 19)]
        ports: usize,
        #[arg(long, default_value_t = 3)]
        trials: usize,
        #[arg(long, default_value_t = 1)]
        seed: u64,
    },
}

/// Solver choice shared by `solve` and `fit`.
#[derive(clap::Args)]
pub struct SolverArgs {
    /// Starting solver: paper, cone or lifted.
    #[arg(long, default_value = "lifted")]
    method: Method,
    /// Skip the maximum-likelihood refinement.
    #[arg(long)]
    no_refine: bool,
}

impl SolverArgs {
    fn options(&self) -> SolveOptions {
        SolveOptions {
            method: self.method,
            refine: !self.no_refine,
        }
    }
}

pub fn run(command: CalibCommand) -> Result<(), CliError> {
    match command {
        CalibCommand::Solve {
            fields,
            intensities,
            out,
            solver,
        } => {
            let fit = solve(&read_fields(&fields)?, &intensities, solver.options())?;
            write_fit(&out, &fit)
        }
        CalibCommand::Plan {
            model,
            queries,
            stroke_rad,
            seed,
            out,
        } => plan(&model, queries, stroke_rad, seed, &out),
        CalibCommand::Simulate {
            plan,
            lantern,
            read_noise,
            photons,
            seed,
            out,
        } => {
            let commands: Array<f64> = read_npy(&plan.join(COMMANDS), "commands")?;
            let lantern = load_model(&lantern)?;
            let origin = plan.join(COMMANDS).display().to_string();
            commands.require_shape(&origin, "commands", &[None, Some(lantern.n_modes())])?;
            commands.require_finite(&origin, "commands")?;
            let noise = BenchNoise {
                read_noise,
                photons,
                seed,
            };
            let y = simulate_intensities(&lantern, &commands.data, noise)?;
            write_npy(&out, &[commands.shape[0], lantern.n_ports()], &y)?;
            Ok(())
        }
        CalibCommand::Fit {
            plan,
            intensities,
            out,
            model_out,
            solver,
        } => {
            let fields = read_fields(&plan.join(FIELDS))?;
            let basis = model_out.as_ref().map(|_| load_model(&plan.join(BASIS))).transpose()?;
            let fit = solve(&fields, &intensities, solver.options())?;
            let fitted = basis.map(|b| b.with_propagation(fit.propagation.clone())).transpose()?;
            write_fit(&out, &fit)?;
            if let (Some(path), Some(model)) = (model_out, fitted) {
                save_model(&model, &path)?;
            }
            Ok(())
        }
        CalibCommand::Study {
            out,
            ports,
            trials,
            seed,
        } => {
            let rows = study(&out, ports, trials, seed)?;
            print!("{}", study_table(&rows));
            Ok(())
        }
    }
}

/// Probe fields complex128 [Q, N].
fn read_fields(path: &Path) -> Result<Array<C64>, CliError> {
    let fields: Array<C64> = read_npy(path, "fields")?;
    fields.require_shape(&path.display().to_string(), "fields", &[None, None])?;
    Ok(fields)
}

/// Validates the intensities against the fields and solves.
fn solve(fields: &Array<C64>, intensities: &Path, options: SolveOptions) -> Result<Characterization, CliError> {
    let (q, n) = (fields.shape[0], fields.shape[1]);
    let y: Array<f64> = read_npy(intensities, "intensities")?;
    let origin = intensities.display().to_string();
    y.require_shape(&origin, "intensities", &[Some(q), Some(n)])?;
    let probes = ProbeSet::new(&origin, n, fields.data.clone(), y.data)?;
    Ok(characterize(&origin, &probes, options)?)
}

/// `A.npy`, `A_sigma.npy` and `A.json` beside it.
pub fn write_fit(out: &Path, fit: &Characterization) -> Result<(), CliError> {
    let n = fit.n;
    let stem = out.file_stem().and_then(|s| s.to_str()).unwrap_or("A");
    let sigma_path = out.with_file_name(format!("{stem}_sigma.npy"));
    let json_path = out.with_file_name(format!("{stem}.json"));
    let norm = fit.propagation.iter().map(|z| z.norm_sqr()).sum::<f64>().sqrt();
    let relative_sigma = fit.sigma.iter().map(|s| s * s).sum::<f64>().sqrt() / norm;
    let summary = json!({
        "ports": n,
        "method": fit.options.method.name(),
        "refined": fit.options.refine,
        "relative_uncertainty": relative_sigma,
        "residual_rms_per_port": fit.residual_rms,
        "gauge": "each row's element 0 real and non-negative (the row phases are unobservable)",
    });
    write_npy(out, &[n, n], &fit.propagation)?;
    write_npy(&sigma_path, &[n, n], &fit.sigma)?;
    let text = serde_json::to_string_pretty(&summary).expect("the summary serialises");
    std::fs::write(&json_path, text).map_err(|e| CliError::io(&json_path, e))?;
    println!(
        "A [{n} x {n}] by {}{}: relative uncertainty {relative_sigma:.2e}",
        fit.options.method.name(),
        if fit.options.refine { " + refinement" } else { "" }
    );
    Ok(())
}

fn plan(model_path: &Path, probes: usize, stroke_rad: f64, seed: u64, out: &Path) -> Result<(), CliError> {
    let model = load_model(model_path)?;
    let origin = model_path.display().to_string();
    let basis = FittingBasis::new(&origin, &model, stroke_rad)?;
    let plan = ProbePlan::new(&origin, &model, &basis, probes, stroke_rad, seed)?;
    let projector = LanternModel::from_ports(
        model.pupil_pixels(),
        model.pupil_amplitude().to_vec(),
        model.modes().to_vec(),
        basis.projector(&model)?,
        model.wavelength_m(),
    )?;
    let (q, n, m) = (plan.len(), plan.n, plan.n_modes);
    let summary = json!({
        "model": model_path.display().to_string(),
        "ports": n,
        "modes": m,
        "probes": q,
        "basis_probes": n,
        "stroke_rad": stroke_rad,
        "seed": seed,
        "fitting_basis_condition_number": basis.condition_number,
        "interaction_singular_values": basis.singular_values,
        "files": {
            "commands": "commands.npy float64 [Q, M]: modal commands to apply, radians per unit mode",
            "fields": "fields.npy complex128 [Q, N]: fitting-basis coordinates of each probe",
            "basis": "basis.npz: lantern-model file whose port amplitudes are the fitting-basis coordinates",
        },
    });
    std::fs::create_dir_all(out).map_err(|e| CliError::io(out, e))?;
    write_npy(&out.join(COMMANDS), &[q, m], &plan.commands)?;
    write_npy(&out.join(FIELDS), &[q, n], &plan.fields)?;
    save_model(&projector, &out.join(BASIS))?;
    let path = out.join(PLAN_JSON);
    let text = serde_json::to_string_pretty(&summary).expect("the plan serialises");
    std::fs::write(&path, text).map_err(|e| CliError::io(&path, e))?;
    println!(
        "{q} probes ({n} basis, {} queries of {stroke_rad} rad RMS); fitting-basis condition number {:.1}",
        q - n,
        basis.condition_number
    );
    Ok(())
}

fn solver_label(row: &StudyRow) -> String {
    format!(
        "{}{}",
        row.options.method.name(),
        if row.options.refine { "+refine" } else { "" }
    )
}

/// Runs the study, writes `study.csv`, `study_noise.png` and `study_probes.png` into `out`.
pub fn study(out: &Path, ports: usize, trials: usize, seed: u64) -> Result<Vec<StudyRow>, CliError> {
    if ports < 2 {
        return Err(CliError::Usage("--ports must be at least 2".into()));
    }
    std::fs::create_dir_all(out).map_err(|e| CliError::io(out, e))?;
    let total = 5 * Method::ALL.len() * 2 * trials.max(1);
    let bar = indicatif::ProgressBar::new(total as u64);
    let rows = run_study(ports, trials, seed, || bar.inc(1))?;
    bar.finish_and_clear();
    let mut csv = String::from("read_noise,probes,solver,median_error,max_error,median_seconds\n");
    for r in &rows {
        csv += &format!(
            "{},{},{},{:.6e},{:.6e},{:.6e}\n",
            r.case.read_noise,
            r.case.probes,
            solver_label(r),
            r.median_error,
            r.max_error,
            r.median_seconds
        );
    }
    let path = out.join("study.csv");
    std::fs::write(&path, csv).map_err(|e| CliError::io(&path, e))?;
    let q = ports * ports;
    let labels: Vec<String> = rows.iter().take(2 * Method::ALL.len()).map(solver_label).collect();
    let sweep = |pick: &dyn Fn(&StudyRow) -> Option<f64>| -> Vec<Series> {
        labels
            .iter()
            .map(|label| Series {
                name: label.clone(),
                points: rows
                    .iter()
                    .filter(|r| &solver_label(r) == label)
                    .filter_map(|r| pick(r).map(|x| (x, r.median_error.max(1e-16))))
                    .collect(),
            })
            .collect()
    };
    let noise = sweep(&|r| (r.case.probes == q).then_some(r.case.read_noise * 100.0));
    let probes = sweep(&|r| (r.case.read_noise == 1e-2).then_some(r.case.probes as f64 / q as f64));
    line_plot(
        &out.join("study_noise.png"),
        &LineAxes {
            title: &format!("{ports}-port characterization, Q = N^2 = {q}, median of {trials}"),
            x_label: "read noise (% of the mean intensity)",
            y_label: "relative error of A",
            log_y: true,
        },
        &noise,
    )?;
    line_plot(
        &out.join("study_probes.png"),
        &LineAxes {
            title: &format!("{ports}-port characterization, 1 % read noise, median of {trials}"),
            x_label: "probes / N^2",
            y_label: "relative error of A",
            log_y: true,
        },
        &probes,
    )?;
    Ok(rows)
}

/// The study as a Markdown table.
pub fn study_table(rows: &[StudyRow]) -> String {
    let mut table = String::from(
        "| read noise | probes | solver | median error | max error | median time (ms) |\n|---|---|---|---|---|---|\n",
    );
    for r in rows {
        table += &format!(
            "| {} | {} | {} | {:.2e} | {:.2e} | {:.0} |\n",
            r.case.read_noise,
            r.case.probes,
            solver_label(r),
            r.median_error,
            r.max_error,
            r.median_seconds * 1e3
        );
    }
    table
}
