//! `lantern calib solve | plan | simulate | fit | study`: characterization of a lantern's
//! propagation matrix from intensity-only probes (the paper's section 3.4, with an `N x K` matrix
//! on the entrance basis by default). Every input is validated before anything is written.

use std::path::{Path, PathBuf};

use clap::Subcommand;
use lantern_calib::characterization::study::{StudyRow, run_study};
use lantern_calib::entrance_basis::{DEFAULT_EXTRA_ELEMENTS, EntranceBasis, EntranceBasisSpec};
use lantern_calib::fitting_basis::FittingBasis;
use lantern_calib::probe_plan::{ProbePlan, query_commands};
use lantern_calib::simulation::{BenchNoise, simulate_intensities};
use lantern_calib::{CalibError, Characterization, Method, NoiseModel, ProbeSet, SolveOptions, characterize};
use lantern_model::array_io::{Array, read_npy, write_npy};
use lantern_model::model_file::{load_model, save_model};
use lantern_model::{C64, LanternModel};
use rand::SeedableRng;
use serde_json::json;

use crate::cli_error::CliError;
use crate::plot::{LineAxes, Series, line_plot};

/// Names of the files of a plan folder.
const PLAN_JSON: &str = "plan.json";
const COMMANDS: &str = "commands.npy";
const FIELDS: &str = "fields.npy";
const BASIS: &str = "basis.npz";

/// The fitting basis of a plan.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum BasisChoice {
    /// Every guided LP mode of the nominal entrance and the probes' leading focal fields beyond
    /// them: an N x K matrix that does not need the model's lantern to be right.
    Entrance,
    /// The paper's: the model's N - 1 SVD screens and flat, an N x N matrix in the model's input
    /// space (right only when the bench lantern is the model's).
    Model,
}

impl BasisChoice {
    /// The name the CLI takes.
    pub fn name(self) -> &'static str {
        match self {
            BasisChoice::Entrance => "entrance",
            BasisChoice::Model => "model",
        }
    }
}

#[derive(Subcommand)]
pub enum CalibCommand {
    /// Fit A complex128 [N, K] to probe fields F complex128 [Q, K] and intensities Y float64 [Q, N].
    Solve {
        #[arg(long)]
        fields: PathBuf,
        #[arg(long)]
        intensities: PathBuf,
        /// Output A (.npy); its uncertainty goes to <stem>_sigma.npy and <stem>_covariance.npy, a
        /// summary to <stem>.json.
        #[arg(long)]
        out: PathBuf,
        #[command(flatten)]
        solver: SolverArgs,
    },
    /// A probe plan on a model's optics: random query screens (and, for the model basis, its N
    /// basis probes first), their fitting-basis coordinates and the basis.
    Plan {
        /// Lantern model (.npz) of the optics, with at least N - 1 modes (Noll 2..N first).
        #[arg(long)]
        model: PathBuf,
        /// Probes in all (the model basis's N basis probes included, at least N^2 then).
        #[arg(long)]
        queries: usize,
        /// Fitting basis: entrance (N x K, the default) or model (the paper's N x N).
        #[arg(long, value_enum, default_value_t = BasisChoice::Entrance)]
        basis: BasisChoice,
        /// RMS of the query screens: uniform in [0, stroke] for the entrance basis, the stroke
        /// itself for the model basis (and its basis screens) (rad).
        #[arg(long, default_value_t = 1.0)]
        stroke_rad: f64,
        /// Entrance basis: principal components beyond the entrance's guided modes.
        #[arg(long, default_value_t = DEFAULT_EXTRA_ELEMENTS)]
        extra_elements: usize,
        /// Entrance basis: f-number of the beam onto the entrance (the model's wavelength).
        #[arg(long, default_value_t = lantern_model::Injection::default().f_number)]
        f_number: f64,
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Output folder: commands.npy float64 [Q, M], fields.npy complex128 [Q, K], plan.json, basis.npz.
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
        /// Photons a frame into the focal plane (Poisson shot noise), if set.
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
        /// The fitted lantern (.npz), for any reconstructor: to_ports = A times the plan's basis.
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
    /// Photons a frame into the focal plane, as `calib simulate --photons`: the fit weights each
    /// intensity by its Poisson variance (iteratively reweighted, the maximum likelihood).
    #[arg(long)]
    photons: Option<f64>,
    /// With --photons: Gaussian read noise besides, a fraction of the mean intensity.
    #[arg(long, default_value_t = 0.0)]
    read_noise: f64,
}

impl SolverArgs {
    fn options(&self) -> SolveOptions {
        SolveOptions {
            method: self.method,
            refine: !self.no_refine,
            noise: NoiseModel {
                photons: self.photons,
                read_noise: self.read_noise,
            },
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
            basis,
            stroke_rad,
            extra_elements,
            f_number,
            seed,
            out,
        } => plan(
            &model,
            &PlanSettings {
                probes: queries,
                basis,
                stroke_rad,
                extra_elements,
                f_number,
                seed,
            },
            &out,
        ),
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
            let basis = model_out
                .as_ref()
                .map(|_| load_basis(&plan, fields.shape[1]))
                .transpose()?;
            let fit = solve(&fields, &intensities, solver.options())?;
            let fitted = basis.map(|b| b.followed_by(&fit.propagation, fit.ports)).transpose()?;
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

/// A plan's basis (`basis.npz`), checked against its fields' `elements`.
fn load_basis(plan: &Path, elements: usize) -> Result<LanternModel, CliError> {
    let path = plan.join(BASIS);
    let basis = load_model(&path)?;
    if basis.n_ports() != elements {
        return Err(CliError::Usage(format!(
            "{}: to_ports has {} rows, the plan's fields.npy {elements} fitting-basis elements",
            path.display(),
            basis.n_ports()
        )));
    }
    Ok(basis)
}

/// Probe fields complex128 [Q, N].
fn read_fields(path: &Path) -> Result<Array<C64>, CliError> {
    let fields: Array<C64> = read_npy(path, "fields")?;
    fields.require_shape(&path.display().to_string(), "fields", &[None, None])?;
    Ok(fields)
}

/// Validates the intensities against the fields and solves.
fn solve(fields: &Array<C64>, intensities: &Path, options: SolveOptions) -> Result<Characterization, CliError> {
    let (q, k) = (fields.shape[0], fields.shape[1]);
    let y: Array<f64> = read_npy(intensities, "intensities")?;
    let origin = intensities.display().to_string();
    if y.shape.len() != 2 || y.shape[0] != q {
        return Err(lantern_model::ModelError::Shape {
            origin,
            array: "intensities".into(),
            found: y.shape,
            expected: format!("[{q}, N] (a row for each of the {q} probes, a column a port)"),
        }
        .into());
    }
    let probes = ProbeSet::new(&origin, y.shape[1], k, fields.data.clone(), y.data)?;
    Ok(characterize(&origin, &probes, options)?)
}

/// `A.npy`, `A_sigma.npy`, `A_covariance.npy` and `A.json` beside it.
pub fn write_fit(out: &Path, fit: &Characterization) -> Result<(), CliError> {
    let (n, k) = (fit.ports, fit.elements);
    let stem = out.file_stem().and_then(|s| s.to_str()).unwrap_or("A");
    let sigma_path = out.with_file_name(format!("{stem}_sigma.npy"));
    let covariance_path = out.with_file_name(format!("{stem}_covariance.npy"));
    let json_path = out.with_file_name(format!("{stem}.json"));
    let relative_sigma = relative_uncertainty(fit);
    let noise = fit.options.noise;
    let summary = json!({
        "ports": n,
        "elements": k,
        "method": fit.options.method.name(),
        "refined": fit.options.refine,
        "noise_model": match noise.photons {
            Some(p) => format!("Poisson, {p} photons a frame, read noise {} of the mean intensity", noise.read_noise),
            None => "read noise (unweighted least squares)".into(),
        },
        "relative_uncertainty": relative_sigma,
        "residual_rms_per_port": fit.residual_rms,
        "reduced_chi_square_per_port": fit.rows.iter().map(|r| r.reduced_chi_square).collect::<Vec<f64>>(),
        "gauge": "each row's element 0 real and non-negative (the row phases are unobservable); A_sigma and A_covariance in the same gauge",
        "files": {
            "A": format!("{stem}.npy complex128 [N, K]: port p's amplitude per unit coordinate k"),
            "sigma": format!("{stem}_sigma.npy float64 [N, K]: sqrt(var Re + var Im) of each element"),
            "covariance": format!("{stem}_covariance.npy float64 [N, 2K, 2K]: covariance of each row's (Re a, Im a)"),
        },
    });
    write_npy(out, &[n, k], &fit.propagation)?;
    write_npy(&sigma_path, &[n, k], &fit.sigma)?;
    write_npy(&covariance_path, &[n, 2 * k, 2 * k], &fit.covariance())?;
    let text = serde_json::to_string_pretty(&summary).expect("the summary serialises");
    std::fs::write(&json_path, text).map_err(|e| CliError::io(&json_path, e))?;
    println!(
        "A [{n} x {k}] by {}{}: relative uncertainty {relative_sigma:.2e}",
        fit.options.method.name(),
        if fit.options.refine { " + refinement" } else { "" }
    );
    Ok(())
}

/// `||sigma|| / ||A||` over all elements.
pub fn relative_uncertainty(fit: &Characterization) -> f64 {
    let norm = fit.propagation.iter().map(|z| z.norm_sqr()).sum::<f64>().sqrt();
    fit.sigma.iter().map(|s| s * s).sum::<f64>().sqrt() / norm
}

/// How a plan is made.
pub struct PlanSettings {
    /// Probes in all.
    pub probes: usize,
    pub basis: BasisChoice,
    pub stroke_rad: f64,
    /// Entrance basis: principal components beyond the guided modes.
    pub extra_elements: usize,
    /// Entrance basis: f-number onto the entrance.
    pub f_number: f64,
    pub seed: u64,
}

/// A plan on `model`'s optics: the model basis's probes then queries at the stroke, or queries of
/// RMS uniform in [0, stroke] and the entrance basis they make.
pub fn make_plan(origin: &str, model: &LanternModel, settings: &PlanSettings) -> Result<MadePlan, CliError> {
    let (n, m) = (model.n_ports(), model.n_modes());
    let probed = n.saturating_sub(1);
    if m < probed || n < 2 {
        return Err(CalibError::TooFewModes {
            origin: origin.into(),
            modes: m,
            ports: n,
            needed: probed.max(1),
        }
        .into());
    }
    let mut rng = rand::rngs::StdRng::seed_from_u64(settings.seed);
    let stroke = settings.stroke_rad;
    let (coordinates, commands, description) = match settings.basis {
        BasisChoice::Model => {
            let basis = FittingBasis::new(origin, model, stroke)?;
            if settings.probes < n * n {
                return Err(CalibError::TooFewProbes {
                    origin: origin.into(),
                    probes: settings.probes,
                    elements: n,
                    needed: n * n,
                    why: "the model basis's lifted start (N^2)".into(),
                }
                .into());
            }
            let mut commands = basis.commands.clone();
            commands.extend(query_commands(
                settings.probes - n,
                probed,
                m,
                (stroke, stroke),
                &mut rng,
            )?);
            let description = json!({
                "kind": "model",
                "basis_probes": n,
                "fitting_basis_condition_number": basis.condition_number,
                "interaction_singular_values": basis.singular_values,
            });
            (basis.coordinates(model)?, commands, description)
        }
        BasisChoice::Entrance => {
            let commands = query_commands(settings.probes, probed, m, (0.0, stroke), &mut rng)?;
            let spec = EntranceBasisSpec {
                extra_elements: settings.extra_elements,
                ..EntranceBasisSpec::default()
            };
            let basis = EntranceBasis::new(origin, model, settings.f_number, spec, &commands)?;
            let description = json!({
                "kind": "entrance",
                "guided_modes": basis.guided,
                "extra_elements": basis.len() - basis.guided,
                "labels": basis.labels,
                "residual_singular_values": basis.residual_singular_values,
                "entrance": spec.entrance,
                "f_number": settings.f_number,
            });
            (basis.coordinates, commands, description)
        }
    };
    Ok(MadePlan {
        plan: ProbePlan::new(origin, &coordinates, commands)?,
        coordinates,
        description,
    })
}

/// A plan, its basis as a coordinates model (`basis.npz`) and its description.
pub struct MadePlan {
    pub plan: ProbePlan,
    pub coordinates: LanternModel,
    pub description: serde_json::Value,
}

fn plan(model_path: &Path, settings: &PlanSettings, out: &Path) -> Result<(), CliError> {
    let model = load_model(model_path)?;
    let origin = model_path.display().to_string();
    let made = make_plan(&origin, &model, settings)?;
    let (q, k, m) = (made.plan.len(), made.plan.elements, made.plan.n_modes);
    let summary = json!({
        "model": model_path.display().to_string(),
        "elements": k,
        "modes": m,
        "probed_modes": model.n_ports() - 1,
        "probes": q,
        "stroke_rad": settings.stroke_rad,
        "seed": settings.seed,
        "basis": made.description,
        "files": {
            "commands": "commands.npy float64 [Q, M]: modal commands to apply, radians per unit mode",
            "fields": "fields.npy complex128 [Q, K]: fitting-basis coordinates of each probe",
            "basis": "basis.npz: lantern-model file whose K port amplitudes are the fitting-basis coordinates",
        },
    });
    std::fs::create_dir_all(out).map_err(|e| CliError::io(out, e))?;
    write_npy(&out.join(COMMANDS), &[q, m], &made.plan.commands)?;
    write_npy(&out.join(FIELDS), &[q, k], &made.plan.fields)?;
    save_model(&made.coordinates, &out.join(BASIS))?;
    let path = out.join(PLAN_JSON);
    let text = serde_json::to_string_pretty(&summary).expect("the plan serialises");
    std::fs::write(&path, text).map_err(|e| CliError::io(&path, e))?;
    println!(
        "{q} probes of at most {} rad RMS in the {} basis of {k} elements",
        settings.stroke_rad,
        settings.basis.name()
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
