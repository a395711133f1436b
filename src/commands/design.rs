//! `lantern design optimize | evaluate | sweep | merge | levels | tolerance`: lantern design search on the figures of
//! merit of `lantern-design`, with its report, plots and batch shards.

use std::path::{Path, PathBuf};

use clap::{Args, Subcommand};
use lantern_design::evaluation_log::{self, Evaluation, EvaluationLog};
use lantern_design::figures_of_merit::quantum_limit_rad;
use lantern_design::{
    DesignConfig, DesignError, DesignStudy, Fidelity, FiguresOfMerit, LanternDesign, Optimisation, SearchSettings,
    Shard, figures_of_merit, latin_hypercube, merge_shards, optimise,
};
use lantern_model::grid::Grid;
use lantern_model::lantern_geometry::LanternGeometry;
use lantern_model::model_file::save_model;
use lantern_model::{Injection, LanternModel};
use serde_json::json;

use crate::cli_error::CliError;
use crate::plot::{Image, LineAxes, Series, image_grid, line_plot};
use crate::port_cache::PortCacheArgs;
use crate::progress::progress_bar;

#[derive(Subcommand)]
pub enum DesignCommand {
    /// Search the config's free parameters on the fast model, verify the paper's and the best
    /// design on the full one; writes best.toml, best_design.toml, report.json, evaluations.csv,
    /// figures and the two full-level lantern models into --out.
    Optimize(OptimizeArgs),
    /// Print the figures of merit of one geometry (a `lantern bpm` TOML).
    Evaluate(EvaluateArgs),
    /// Evaluate a seeded Latin hypercube of the config's free parameters, or one shard of it.
    Sweep(SweepArgs),
    /// Join the shards of a sweep into sweep.csv and report its best design.
    Merge(MergeArgs),
    /// Score the same designs at the fast and the full level: does the fast level rank their
    /// Cramer-Rao bounds as the full one does? Writes levels.csv, levels.json, levels.png.
    Levels(super::design_levels::LevelsArgs),
    /// How a design's CRB gain over the config's reference holds under fabrication and alignment
    /// errors (the config's `[tolerance]` box); writes tolerance.csv, tolerance.json, tolerance.png.
    Tolerance(super::design_tolerance::ToleranceArgs),
}

#[derive(Args)]
pub struct OptimizeArgs {
    /// Design study (TOML), e.g. examples/design-19port.toml.
    #[arg(long)]
    pub config: PathBuf,
    #[arg(long)]
    pub out: PathBuf,
    /// Replay the evaluations already in --out/evaluations.csv (an interrupted run goes on).
    #[arg(long)]
    pub resume: bool,
    /// Override the config's iteration budget.
    #[arg(long)]
    pub iterations: Option<u64>,
    /// Skip the full-fidelity verification (report.json holds null there).
    #[arg(long)]
    pub skip_full: bool,
    /// Then the best design's tolerance study on the full level (the config's `[tolerance]`
    /// box: 25 cases, each fibre error a beam propagation), into report.json and tolerance.*.
    #[arg(long, conflicts_with = "skip_full")]
    pub tolerance: bool,
    /// The port cache, for the paper's design on every level and the best on the full one.
    #[command(flatten)]
    pub cache: PortCacheArgs,
}

#[derive(Args)]
pub struct EvaluateArgs {
    /// Lantern geometry (TOML), e.g. examples/paper-19port.toml or a best.toml; or a design
    /// (a best_design.toml), which also gives the f-number and the sensed modes.
    #[arg(long)]
    pub geometry: PathBuf,
    /// Injection f-number (default: the design's, else 6.5).
    #[arg(long)]
    pub f_number: Option<f64>,
    /// Sensed Zernike modes, Noll 2..=(modes + 1) (default: the design's, else 9).
    #[arg(long)]
    pub modes: Option<usize>,
    /// `fast` or `full` (the config's levels, by default the coarse and the paper's BPM grid), or `ideal`.
    #[arg(long, default_value = "fast")]
    pub fidelity: String,
    /// A design study whose merit settings and fidelity levels to use.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Also write the figures as JSON here.
    #[arg(long)]
    pub json: Option<PathBuf>,
    #[command(flatten)]
    pub cache: PortCacheArgs,
}

#[derive(Args)]
pub struct SweepArgs {
    #[arg(long)]
    pub config: PathBuf,
    #[arg(long)]
    pub out: PathBuf,
    /// Part i of n (0 <= i < n): every n-th point from i; writes sweep-i-of-n.csv.
    #[arg(long, default_value = "0/1")]
    pub shard: Shard,
}

#[derive(Args)]
pub struct MergeArgs {
    #[arg(long)]
    pub config: PathBuf,
    /// The folder holding the shards' files.
    #[arg(long)]
    pub out: PathBuf,
    /// Number of shards the sweep was split into.
    #[arg(long)]
    pub shards: usize,
}

/// `--design-fast`: `coarse` (the coarse BPM) or `ideal` (the ideal lantern, unitary seed 1).
pub fn parse_fast_fidelity(s: &str) -> Result<Fidelity, String> {
    match s {
        "coarse" => Ok(Fidelity::coarse()),
        "ideal" => Ok(Fidelity::Ideal { unitary_seed: 1 }),
        _ => Err(format!("`{s}`: expected coarse or ideal")),
    }
}

impl From<DesignError> for CliError {
    fn from(e: DesignError) -> Self {
        match e {
            DesignError::Model(m) => CliError::Model(m),
            other => CliError::Usage(other.to_string()),
        }
    }
}

pub fn run(command: &DesignCommand) -> Result<(), CliError> {
    match command {
        DesignCommand::Optimize(args) => {
            let config = DesignConfig::load(&args.config)?;
            let cache = args.cache.dir();
            let report = optimize(
                &config,
                &args.out,
                args.resume,
                args.iterations,
                !args.skip_full,
                args.tolerance,
                cache.as_deref(),
            )?;
            println!(
                "wrote {} (CRB {} -> {} rad on the fast model, {} evaluations)",
                args.out.join("report.json").display(),
                report["paper"]["fast"]["crb_rad"],
                report["best"]["fast"]["crb_rad"],
                report["search"]["evaluations"]
            );
            Ok(())
        }
        DesignCommand::Evaluate(args) => evaluate(args),
        DesignCommand::Sweep(args) => sweep(args),
        DesignCommand::Merge(args) => merge(args),
        DesignCommand::Levels(args) => super::design_levels::levels(args),
        DesignCommand::Tolerance(args) => super::design_tolerance::tolerance(args),
    }
}

/// The study of a config at `fidelity`: its space, merit, weights, with the reference design's
/// throughput on that level as the objective's floor. Returns the reference's evaluation too,
/// its ports taken from and kept in `cache` (a resumed run does not propagate them again).
fn study(
    config: &DesignConfig,
    fidelity: &Fidelity,
    origin: &str,
    cache: Option<&Path>,
) -> Result<(DesignStudy, Evaluation), CliError> {
    let mut study = DesignStudy::from_config(config, origin)?;
    let reference = study.calibrate_floors(fidelity, cache, origin)?;
    Ok((study, reference))
}

/// The level `--fidelity NAME` names: `fast` or `full` (the config's levels) or `ideal`.
pub(crate) fn named_fidelity(config: &DesignConfig, name: &str) -> Result<Fidelity, CliError> {
    match name {
        "fast" => Ok(config.fidelity.fast),
        "full" => Ok(config.fidelity.full),
        "ideal" => Ok(Fidelity::Ideal { unitary_seed: 1 }),
        other => Err(CliError::Usage(format!(
            "--fidelity {other}: expected fast, full or ideal"
        ))),
    }
}

/// A design's lantern model at the full level, with a progress bar over the BPM steps; saved to
/// `model_path` (for `lantern loop --model`, `lantern recon`, ...).
fn full_model(
    study: &DesignStudy,
    design: &LanternDesign,
    fidelity: &Fidelity,
    cache: Option<&Path>,
    model_path: &Path,
) -> Result<LanternModel, CliError> {
    let geometry = design.geometry()?;
    let steps = fidelity
        .basis_run(&geometry)?
        .map_or(0, |run| run.steps_per_port() * run.geometry.ports());
    let name = format!("full model, {}", model_path.display());
    let bar = progress_bar(&name, steps as u64);
    let model = fidelity.model(
        &geometry,
        design.injection(study.pupil_pixels)?,
        &design.sensed_nolls,
        cache,
        &|| bar.inc(1),
    );
    bar.finish_and_clear();
    let model = model?;
    save_model(&model, model_path)?;
    Ok(model)
}

/// The paper's lantern (the config's design) and a design on the full level.
pub(crate) struct FullLevel {
    pub paper: FiguresOfMerit,
    pub best: FiguresOfMerit,
    pub paper_model: LanternModel,
    pub best_model: LanternModel,
    /// The study scored against the full level's own floor: the paper's throughput there.
    pub study: DesignStudy,
}

/// The paper's lantern (the config's design, or `paper_model` where it is already made on the full
/// level) and `design` on the full level, their lantern models saved to
/// `out/paper_full_model.npz` and `out/best_full_model.npz`.
fn verified_at_full(
    study: &DesignStudy,
    config: &DesignConfig,
    design: &LanternDesign,
    paper_model: Option<LanternModel>,
    out: &Path,
    cache: Option<&Path>,
) -> Result<FullLevel, CliError> {
    let full = &config.fidelity.full;
    let paper_path = out.join("paper_full_model.npz");
    let paper_model = match paper_model {
        Some(model) => {
            save_model(&model, &paper_path)?;
            model
        }
        None => full_model(study, &config.design, full, cache, &paper_path)?,
    };
    let best_model = full_model(study, design, full, cache, &out.join("best_full_model.npz"))?;
    let paper = figures_of_merit(&paper_model, &study.merit)?;
    let best = figures_of_merit(&best_model, &study.merit)?;
    Ok(FullLevel {
        study: DesignStudy {
            reference_throughput: paper.throughput,
            case_reference_throughputs: Vec::new(),
            ..study.clone()
        },
        paper,
        best,
        paper_model,
        best_model,
    })
}

/// [`verified_at_full`] of the config's study, `design` against the paper's lantern.
pub(crate) fn compare_at_full(
    config: &DesignConfig,
    design: &LanternDesign,
    paper_model: Option<LanternModel>,
    out: &Path,
    cache: Option<&Path>,
) -> Result<FullLevel, CliError> {
    std::fs::create_dir_all(out).map_err(|e| CliError::io(out, e))?;
    let study = DesignStudy::from_config(config, "design config")?;
    verified_at_full(&study, config, design, paper_model, out, cache)
}

/// Figures and objective, against the floor of `study`'s level, as JSON.
pub(crate) fn figures_json(study: &DesignStudy, figures: &FiguresOfMerit) -> serde_json::Value {
    let mut v = serde_json::to_value(figures).expect("figures serialise");
    v["objective"] = json!(study.weights.value(figures, study.reference_throughput));
    v
}

/// `lantern design optimize`; returns report.json's content. Also the paper job's stage.
pub fn optimize(
    config: &DesignConfig,
    out: &Path,
    resume: bool,
    iterations: Option<u64>,
    verify_full: bool,
    tolerance: bool,
    cache: Option<&Path>,
) -> Result<serde_json::Value, CliError> {
    std::fs::create_dir_all(out).map_err(|e| CliError::io(out, e))?;
    let origin = "design config";
    let (study_fast, reference) = study(config, &config.fidelity.fast, origin, cache)?;
    let mut search = config.search;
    if let Some(n) = iterations {
        search.iterations = n;
    }
    let names: Vec<String> = config.free.iter().map(|f| f.parameter.to_string()).collect();
    let u0 = study_fast.space.base_coordinates();
    let stage = SearchStage {
        study: &study_fast,
        fidelity: &config.fidelity.fast,
        name: "search",
    };
    let first = stage.run(
        &u0,
        Some(&reference),
        &search,
        &out.join("evaluations.csv"),
        &names,
        resume,
    )?;
    plot_convergence(&out.join("convergence.png"), &first.0.evaluations, reference.objective)?;
    // The refinement: a local search from the fast winner on the refine level.
    let refined = match config.fidelity.refine {
        Some(level) if config.refine.iterations > 0 => {
            let (study_refine, reference_refine) = study(config, &level, origin, cache)?;
            let stage = SearchStage {
                study: &study_refine,
                fidelity: &level,
                name: "refinement",
            };
            let settings = config.refine.search(search.seed);
            let path = out.join("evaluations_refine.csv");
            let run = stage.run(&first.0.result.best, None, &settings, &path, &names, resume)?;
            plot_convergence(
                &out.join("convergence_refine.png"),
                &run.0.evaluations,
                reference_refine.objective,
            )?;
            Some((study_refine, reference_refine, level, run))
        }
        _ => None,
    };
    let optimisation = match &refined {
        Some((_, _, _, (run, _))) => run.clone(),
        None => first.0.clone(),
    };
    let study = &study_fast;
    let best_design = optimisation.best.clone();
    // The best's figures at the fast level are in the search's log unless the refinement moved it.
    let best_fast = match optimisation.best_figures().filter(|_| refined.is_none()) {
        Some(f) => f,
        None => study.figures(&best_design, &config.fidelity.fast, None, &|| {})?,
    };
    let paper_fast = reference.figures.expect("the reference was evaluated");
    let verified = if verify_full {
        Some(verified_at_full(study, config, &best_design, None, out, cache)?)
    } else {
        None
    };
    let geometry = best_design.geometry()?;
    let best_path = out.join("best.toml");
    let header = format!(
        "# Best design of `lantern design optimize` (objective {:.5}), at f/{} sensing Noll {:?}.\n\
         # Beam-propagate it with `lantern bpm --geometry {}`.\n",
        optimisation.result.best_value,
        best_design.f_number,
        best_design.sensed_nolls,
        best_path.display()
    );
    write_text(&best_path, &(header + &geometry.to_toml()))?;
    write_text(&out.join("best_design.toml"), &best_design.to_toml())?;
    plot_layouts(&out.join("layouts.png"), &config.design.geometry()?, &geometry)?;
    let (paper_full, best_full, study_full) = match verified {
        Some(v) => (Some(v.paper), Some(v.best), Some(v.study)),
        None => (None, None, None),
    };
    let full_json = |f: Option<FiguresOfMerit>| f.zip(study_full.as_ref()).map(|(f, s)| figures_json(s, &f));
    let refine_json = match &refined {
        Some((study_refine, reference_refine, level, run)) => {
            let best = match run.0.best_figures() {
                Some(f) => f,
                None => study_refine.figures(&best_design, level, None, &|| {})?,
            };
            json!({
                "paper": figures_json(study_refine, &reference_refine.figures.expect("the reference was evaluated")),
                "best": figures_json(study_refine, &best),
                "stats": search_stats(&config.refine.search(search.seed), run),
                "fidelity": level.describe(),
            })
        }
        None => serde_json::Value::Null,
    };
    let best_parameters: serde_json::Map<String, serde_json::Value> = names
        .iter()
        .zip(study.space.values(&optimisation.result.best))
        .map(|(n, v)| (n.clone(), json!(v)))
        .collect();
    let quantum_limit_rad = quantum_limit(&config.design, config.pupil_pixels, config.merit.photons)?;
    let tolerance = match (&study_full, paper_full) {
        (Some(s), Some(paper)) if tolerance => {
            let report = super::design_tolerance::run(s, paper, &best_design, &config.fidelity.full, cache, out)?;
            serde_json::to_value(report).expect("the tolerance report serialises")
        }
        _ => serde_json::Value::Null,
    };
    let report = json!({
        "quantum_limit_rad": quantum_limit_rad,
        "paper": {"fast": figures_json(study, &paper_fast), "refine": refine_json["paper"], "full": full_json(paper_full)},
        "best": {"fast": figures_json(study, &best_fast), "refine": refine_json["best"], "full": full_json(best_full)},
        "best_parameters": best_parameters,
        "free": config.free,
        "fidelity": {"fast": config.fidelity.fast.describe(), "full": config.fidelity.full.describe()},
        "merit": config.merit,
        "objective_weights": config.objective,
        // The searches minimised the mean objective over this many built lanterns (1: the
        // nominal design; the figures' `objective` fields are always the nominal one's).
        "objective_cases": study.cases.len(),
        "search": search_stats(&search, &first),
        "refine": {"stats": refine_json["stats"], "fidelity": refine_json["fidelity"]},
        "tolerance": tolerance,
        "files": ["best.toml", "best_design.toml", "evaluations.csv", "convergence.png", "layouts.png",
            "paper_full_model.npz", "best_full_model.npz", "evaluations_refine.csv", "convergence_refine.png"],
    });
    write_text(
        &out.join("report.json"),
        &serde_json::to_string_pretty(&report).expect("the report serialises"),
    )?;
    Ok(report)
}

/// One search of a study at one level, with its progress bar and log.
struct SearchStage<'a> {
    study: &'a DesignStudy,
    fidelity: &'a Fidelity,
    name: &'a str,
}

impl SearchStage<'_> {
    /// Searches from `start` (whose evaluation at this level, when already made, is not made
    /// again), logging to `log_path`; the optimisation and its wall time.
    fn run(
        &self,
        start: &[f64],
        at_start: Option<&Evaluation>,
        search: &SearchSettings,
        log_path: &Path,
        names: &[String],
        resume: bool,
    ) -> Result<(Optimisation, f64), CliError> {
        // What the logged objective means: a resumed run replays rows only if it is unchanged.
        let definition = serde_json::to_string_pretty(&json!({
            "fidelity": self.fidelity, "merit": self.study.merit, "weights": self.study.weights,
            "pupil_pixels": self.study.pupil_pixels, "cases": self.study.cases, "tolerances": self.study.tolerances,
        }))
        .expect("the objective serialises");
        let definition_path = log_path.with_extension("objective.json");
        if resume
            && let Ok(logged) = std::fs::read_to_string(&definition_path)
            && logged != definition
        {
            return Err(CliError::Usage(format!(
                "--resume: {} was logged with another objective (fidelity, merit, weights or [tolerance]; see {}): \
                 run without --resume or into a new --out",
                log_path.display(),
                definition_path.display()
            )));
        }
        write_text(&definition_path, &definition)?;
        let mut log = EvaluationLog::create(log_path, names, resume)?;
        if let Some(e) = at_start {
            log.remember(e.clone());
        }
        let bar = progress_bar(
            &format!("design {} (evaluations)", self.name),
            search.expected_evaluations(names.len()),
        );
        let started = std::time::Instant::now();
        let optimisation = optimise(self.study, self.fidelity, start, search, &log, &|e| {
            bar.set_message(format!("objective {:.4}", e.objective));
            bar.set_position(e.index as u64 + 1);
            bar.set_length(bar.length().unwrap_or(0).max(e.index as u64 + 1));
        });
        bar.finish_and_clear();
        Ok((optimisation?, started.elapsed().as_secs_f64()))
    }
}

/// A search's figures for the report.
fn search_stats(settings: &SearchSettings, (run, seconds): &(Optimisation, f64)) -> serde_json::Value {
    let fresh = run.evaluations.len() - run.replayed;
    json!({
        "settings": settings, "evaluations": run.evaluations.len(), "replayed": run.replayed,
        "iterations": run.result.iterations, "seconds": seconds,
        "seconds_per_evaluation": seconds / fresh.max(1) as f64,
    })
}

/// The quantum limit of `design`'s pupil and sensed modes (no lantern can beat it).
fn quantum_limit(design: &LanternDesign, pupil_pixels: usize, photons: f64) -> Result<f64, CliError> {
    let model = Fidelity::Ideal { unitary_seed: 1 }.model(
        &design.geometry()?,
        design.injection(pupil_pixels)?,
        &design.sensed_nolls,
        None,
        &|| {},
    )?;
    Ok(quantum_limit_rad(&model, photons))
}

pub(crate) fn write_text(path: &Path, text: &str) -> Result<(), CliError> {
    std::fs::write(path, text).map_err(|e| CliError::io(path, e))
}

/// Objective of every evaluation and the best so far, against the paper's.
fn plot_convergence(path: &Path, evaluations: &[Evaluation], paper: f64) -> Result<(), CliError> {
    let mut best = f64::INFINITY;
    let mut best_so_far = Vec::with_capacity(evaluations.len());
    for e in evaluations {
        best = best.min(e.objective);
        best_so_far.push((e.index as f64, best));
    }
    let n = evaluations.len().max(1) as f64;
    line_plot(
        path,
        &LineAxes {
            title: "Design search: objective per evaluation",
            x_label: "evaluation",
            y_label: "objective",
            log_y: false,
        },
        &[
            Series {
                name: "evaluated".into(),
                points: evaluations
                    .iter()
                    .filter(|e| e.objective < lantern_design::objective::INFEASIBLE)
                    .map(|e| (e.index as f64, e.objective))
                    .collect(),
            },
            Series {
                name: "best so far".into(),
                points: best_so_far,
            },
            Series {
                name: "paper's design".into(),
                points: vec![(0.0, paper), (n - 1.0, paper)],
            },
        ],
    )
}

/// The refractive-index maps of the paper's and the best design at the entrance and at the
/// single-mode end.
fn plot_layouts(path: &Path, paper: &LanternGeometry, best: &LanternGeometry) -> Result<(), CliError> {
    let mut maps = Vec::new();
    for (name, g) in [("paper", paper), ("best", best)] {
        for (end, z) in [("entrance", 0.0), ("single-mode end", g.length_um)] {
            let half = 1.15 * g.cladding_radius_um * g.scale_at(z);
            let grid = Grid::cell_centred(200, 2.0 * half);
            let mut n2 = vec![0.0; grid.len()];
            g.index_squared(&grid, z, &mut n2);
            let data: Vec<f64> = n2.iter().map(|v| v.sqrt() - g.jacket_index).collect();
            maps.push((format!("{name}, {end}"), data, grid, half));
        }
    }
    let images: Vec<Image> = maps
        .iter()
        .map(|(title, data, grid, half)| Image {
            data,
            nx: grid.nx,
            ny: grid.ny,
            extent: (-half, *half, -half, *half),
            title: title.clone(),
            log_decades: None,
            circles: vec![],
        })
        .collect();
    image_grid(path, "Index above the jacket (um axes)", &images, 2)
}

/// The lantern `design evaluate` is given: a geometry file, or a design file (recognised by its
/// `rings`) with its f-number and sensed modes.
fn evaluated_lantern(path: &Path) -> Result<(LanternGeometry, Option<LanternDesign>), CliError> {
    let text = std::fs::read_to_string(path).map_err(|e| CliError::io(path, e))?;
    let origin = path.display().to_string();
    if LanternDesign::is_design_toml(&text) {
        let design = LanternDesign::from_toml(&text, &origin)?;
        Ok((design.geometry()?, Some(design)))
    } else {
        Ok((LanternGeometry::from_toml(&text, &origin)?, None))
    }
}

fn evaluate(args: &EvaluateArgs) -> Result<(), CliError> {
    let (geometry, from_design) = evaluated_lantern(&args.geometry)?;
    let config = match &args.config {
        Some(path) => DesignConfig::load(path)?,
        None => DesignConfig::default(),
    };
    let fidelity = named_fidelity(&config, &args.fidelity)?;
    if args.modes == Some(0) {
        return Err(CliError::Usage("--modes must be at least 1".into()));
    }
    let f_number = args
        .f_number
        .or(from_design.as_ref().map(|d| d.f_number))
        .unwrap_or(6.5);
    let nolls: Vec<usize> = match (args.modes, &from_design) {
        (Some(m), _) => (2..2 + m).collect(),
        (None, Some(design)) => design.sensed_nolls.clone(),
        (None, None) => (2..11).collect(),
    };
    let injection = Injection {
        pupil_pixels: config.pupil_pixels,
        f_number,
        wavelength_m: geometry.wavelength_um * 1e-6,
        ..Injection::default()
    }
    .validated()?;
    let steps = fidelity
        .basis_run(&geometry)?
        .map_or(0, |r| r.steps_per_port() * r.geometry.ports());
    let bar = progress_bar("bpm", steps as u64);
    let cache = args.cache.dir();
    let model = fidelity.model(&geometry, injection, &nolls, cache.as_deref(), &|| bar.inc(1))?;
    bar.finish_and_clear();
    let f = figures_of_merit(&model, &config.merit)?;
    println!(
        "design {} at f/{f_number} sensing Noll {nolls:?} on the {}",
        args.geometry.display(),
        fidelity.describe()
    );
    println!(
        "  Cramer-Rao bound at flat ({:.0e} photons): {:.4e} rad RMS over {} modes",
        config.merit.photons,
        f.crb_rad,
        nolls.len()
    );
    println!("  Jacobian condition number: {:.3}", f.condition_number);
    println!(
        "  range: gradient-reconstructor residual {:.4e} rad RMS at {} rad input ({} mixtures)",
        f.range_rms_rad, config.merit.range_input_rms_rad, config.merit.range_samples
    );
    println!("  throughput (flat PSF into the ports): {:.4}", f.throughput);
    println!(
        "  quantum limit of these modes at this photon count: {:.4e} rad RMS",
        quantum_limit_rad(&model, config.merit.photons)
    );
    if let Some(path) = &args.json {
        let v = json!({"geometry": args.geometry, "f_number": f_number, "sensed_nolls": nolls,
            "fidelity": fidelity.describe(), "figures": f});
        write_text(path, &serde_json::to_string_pretty(&v).expect("serialises"))?;
    }
    Ok(())
}

fn sweep(args: &SweepArgs) -> Result<(), CliError> {
    let config = DesignConfig::load(&args.config)?;
    let origin = args.config.display().to_string();
    std::fs::create_dir_all(&args.out).map_err(|e| CliError::io(&args.out, e))?;
    let (study, _) = study(&config, &config.fidelity.fast, &origin, None)?;
    let points = latin_hypercube(config.sweep.samples, study.space.dimension(), config.sweep.seed);
    let mine = args.shard.indices(points.len());
    let names: Vec<String> = config.free.iter().map(|f| f.parameter.to_string()).collect();
    let path = args.shard.file(&args.out);
    let log = EvaluationLog::create(&path, &names, false)?;
    let bar = progress_bar("design sweep", mine.len() as u64);
    for &i in &mine {
        let mut e = study.evaluate(&points[i], &config.fidelity.fast, None, &|| {});
        e.index = i;
        log.record(e, false)?;
        bar.inc(1);
    }
    bar.finish_and_clear();
    println!(
        "wrote {} ({} of the sweep's {} designs, shard {}/{})",
        path.display(),
        mine.len(),
        points.len(),
        args.shard.index,
        args.shard.count
    );
    Ok(())
}

fn merge(args: &MergeArgs) -> Result<(), CliError> {
    let config = DesignConfig::load(&args.config)?;
    let names: Vec<String> = config.free.iter().map(|f| f.parameter.to_string()).collect();
    let rows = merge_shards(&args.out, args.shards, config.sweep.samples, &names)?;
    let path = args.out.join("sweep.csv");
    let mut text = evaluation_log::header(&names) + "\n";
    for e in &rows {
        text += &(evaluation_log::row(e) + "\n");
    }
    write_text(&path, &text)?;
    let best = rows
        .iter()
        .min_by(|a, b| a.objective.total_cmp(&b.objective))
        .expect("a merged sweep has points");
    let values: Vec<String> = names
        .iter()
        .zip(&best.values)
        .map(|(n, v)| format!("{n} = {v:.5}"))
        .collect();
    println!(
        "wrote {} ({} designs from {} shards); best: point {} (objective {:.5}): {}",
        path.display(),
        rows.len(),
        args.shards,
        best.index,
        best.objective,
        values.join(", ")
    );
    Ok(())
}
