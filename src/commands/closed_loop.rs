//! `lantern loop`: the paper's closed-loop study. For each D/r0 one turbulence realisation is
//! run through every configuration (the pyramid alone, and the pyramid with the lantern and each
//! reconstructor), in parallel; it writes `strehl.csv`, `summary.json` and the paper's two plots.

use std::path::{Path, PathBuf};
use std::time::Instant;

use clap::Args;
use lantern_calib::{NeuralReconstructor, stream_seed};
use lantern_loop::lantern_wfs::LanternWfs;
use lantern_loop::modal_dm::ModalDm;
use lantern_loop::pupil::Pupil;
use lantern_loop::pyramid::ModulatedPyramid;
use lantern_loop::pyramid_calibration::PyramidReconstructor;
use lantern_loop::turbulence::InfinitePhaseScreen;
use lantern_loop::{AoSystem, Configuration, LoopRun, Scenario, StageTimes, eventual_strehl};
use lantern_model::model_file::load_model;
use lantern_model::{Injection, LanternModel, Reconstructor};
use rayon::prelude::*;
use serde_json::json;

use crate::cli_error::CliError;
use crate::commands::analyze::{Methods, with_reconstructors};
use crate::commands::model::build_ideal;
use crate::commands::nn::load_optional_network;
use crate::commands::recon::GsArgs;
use crate::plot::{LineAxes, PanelStyle, Series, line_panels, line_plot};
use crate::progress::progress_bar;

/// Every configuration the loop knows, in the order it reports them.
pub const CONFIGURATIONS: [&str; 5] = ["single", "linear", "nn", "gs", "gradient"];

#[derive(Args)]
pub struct LoopArgs {
    /// Scenario (TOML; `examples/paper-scao.toml` is the paper's system).
    #[arg(long)]
    pub config: PathBuf,
    /// D/r0 values to run, at `--r0-wavelength-m` (default: the scenario's).
    #[arg(long, value_delimiter = ',')]
    pub dr0: Option<Vec<f64>>,
    /// The wavelength at which D/r0 is given (default: the scenario's, the paper's 500 nm;
    /// 1.55e-6 gives D/r0 at the sensing wavelength).
    #[arg(long)]
    pub r0_wavelength_m: Option<f64>,
    /// Frames per run (default: the scenario's).
    #[arg(long)]
    pub frames: Option<usize>,
    /// Configurations: `single` (pyramid alone) and one multi-WFS loop per reconstructor.
    #[arg(long, value_delimiter = ',', default_value = "single,linear,nn,gs,gradient")]
    pub configs: Vec<String>,
    /// Lantern model (.npz), instead of the scenario's.
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// Network weights for `nn` (and the gradient solver's warm start), instead of the scenario's.
    #[arg(long)]
    pub net: Option<PathBuf>,
    /// Seed of the turbulence (one stream per D/r0) and of the gradient solver's starts.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Photons per frame into the lantern (Poisson noise on its ports; default: the scenario's, noise free).
    #[arg(long)]
    pub lantern_photons: Option<f64>,
    /// Output folder.
    #[arg(long)]
    pub out: PathBuf,
}

/// One finished run.
pub struct RunSummary {
    pub config: String,
    pub d_over_r0: f64,
    pub run: LoopRun,
}

/// What a study measured.
pub struct LoopStudy {
    pub runs: Vec<RunSummary>,
    pub calibration_s: f64,
    pub signals: usize,
}

impl LoopStudy {
    /// Eventual Strehl of `config` at `d_over_r0`.
    pub fn eventual(&self, config: &str, d_over_r0: f64) -> Option<f64> {
        self.runs
            .iter()
            .find(|r| r.config == config && r.d_over_r0 == d_over_r0)
            .map(|r| eventual_strehl(&r.run.strehl))
    }

    /// Mean time per frame and stage over every run, in milliseconds.
    pub fn stage_ms(&self) -> StageTimes {
        let frames: usize = self.runs.iter().map(|r| r.run.strehl.len()).sum();
        let mut total = StageTimes::default();
        for r in &self.runs {
            total.add(&r.run.times);
        }
        total.scaled(1e3 / frames.max(1) as f64)
    }
}

/// The scenario's lantern model: a file, or the ideal lantern on the scenario's telescope.
pub fn scenario_lantern(scenario: &Scenario, model: Option<&Path>) -> Result<LanternModel, CliError> {
    match model.or(scenario.lantern.model.as_deref()) {
        Some(path) => Ok(load_model(path)?),
        None => {
            let injection = Injection {
                pupil_diameter_m: scenario.telescope.diameter_m,
                pupil_pixels: scenario.lantern.pupil_pixels,
                wavelength_m: scenario.telescope.wavelength_m,
                ..Injection::default()
            };
            Ok(build_ideal(injection, 9, scenario.lantern.seed)?.model)
        }
    }
}

/// Runs the study of `scenario` for `configs`, the lantern `model` with an optional `network`.
pub fn study(
    scenario: &Scenario,
    model: LanternModel,
    network: Option<&NeuralReconstructor>,
    configs: &[String],
    seed: u64,
) -> Result<LoopStudy, CliError> {
    for c in configs {
        if !CONFIGURATIONS.contains(&c.as_str()) {
            return Err(CliError::Usage(format!(
                "--configs: unknown configuration `{c}`, expected some of {}",
                CONFIGURATIONS.join(",")
            )));
        }
    }
    if configs.iter().any(|c| c == "nn") && network.is_none() {
        return Err(CliError::Usage(
            "the `nn` configuration needs trained weights: --net W.npz or lantern.network in the scenario (`lantern nn train`)"
                .into(),
        ));
    }
    let pupil = Pupil::new(scenario.telescope)?;
    let dm = ModalDm::new(&pupil, scenario.dm.modes)?;
    let pyramid = ModulatedPyramid::new(&pupil, scenario.pyramid)?;
    let started = Instant::now();
    let calibration = progress_bar("pyramid interaction matrix", dm.n_modes() as u64);
    let pyramid_reconstructor =
        PyramidReconstructor::calibrate(&pupil, &dm, &pyramid, scenario.pyramid_calibration, &|| {
            calibration.inc(1)
        })?;
    calibration.finish_and_clear();
    let calibration_s = started.elapsed().as_secs_f64();
    let signals = pyramid.n_signals();
    let mut lantern = LanternWfs::new(model, &pupil, &dm)?.with_flux_normalisation(scenario.lantern.normalise_flux);
    if let Some(photons) = scenario.lantern.photons {
        lantern = lantern.with_photon_noise(photons, stream_seed(seed, "lantern photons"))?;
    }
    let ncpa = scenario.ncpa.phase(&pupil)?;
    let system = AoSystem::new(pupil, dm, pyramid, pyramid_reconstructor, lantern, ncpa)?;
    // In the loop the lantern also sees the pyramid's high-order residual, which no sensed-mode
    // screen fits: the misfit is never zero, and extra starts would be tried on every frame.
    let methods = Methods {
        starts: 0,
        seed,
        network,
        gs: GsArgs::default(),
    };
    with_reconstructors(system.lantern.model(), methods, |reconstructors| {
        let pick =
            |name: &str| -> Option<&dyn Reconstructor> { reconstructors.iter().copied().find(|r| r.name() == name) };
        let jobs: Vec<(f64, &String)> = scenario
            .turbulence
            .d_over_r0
            .iter()
            .flat_map(|&d| configs.iter().map(move |c| (d, c)))
            .collect();
        let frames = scenario.control.frames as u64;
        let progress = progress_bar("closed loop", frames * jobs.len() as u64);
        let runs = jobs
            .par_iter()
            .map(|&(d_over_r0, name)| {
                let config = match name.as_str() {
                    "single" => Configuration::Single,
                    other => Configuration::Multi(pick(other).expect("every configuration has a reconstructor")),
                };
                let spec = scenario.turbulence.screen(&scenario.telescope, d_over_r0)?;
                let screen =
                    InfinitePhaseScreen::new(&spec, stream_seed(seed, &format!("turbulence D/r0 = {d_over_r0}")))?;
                let run = system.run(screen, config, &scenario.control, &|| progress.inc(1))?;
                Ok(RunSummary {
                    config: name.clone(),
                    d_over_r0,
                    run,
                })
            })
            .collect::<Result<Vec<_>, lantern_loop::LoopError>>()?;
        progress.finish_and_clear();
        Ok(LoopStudy {
            runs,
            calibration_s,
            signals,
        })
    })
}

/// Writes `strehl.csv`, `summary.json`, `strehl_vs_time.png` and `eventual_strehl.png`.
pub fn write_study(out: &Path, scenario: &Scenario, configs: &[String], study: &LoopStudy) -> Result<(), CliError> {
    std::fs::create_dir_all(out).map_err(|e| CliError::io(out, e))?;
    let mut csv = String::from("frame,config,d_over_r0,strehl\n");
    for r in &study.runs {
        for (frame, s) in r.run.strehl.iter().enumerate() {
            csv += &format!("{frame},{},{},{s:.6}\n", r.config, r.d_over_r0);
        }
    }
    let path = out.join("strehl.csv");
    std::fs::write(&path, csv).map_err(|e| CliError::io(&path, e))?;
    let runs: Vec<_> = study
        .runs
        .iter()
        .map(|r| {
            json!({
                "config": r.config,
                "d_over_r0": r.d_over_r0,
                "d_over_r0_at_sensing": scenario.turbulence.d_over_r0_at_sensing(&scenario.telescope, r.d_over_r0).ok(),
                "eventual_strehl": eventual_strehl(&r.run.strehl),
                "frames": r.run.strehl.len(),
                "lantern_frames": r.run.lantern_frames,
                "mean_lantern_misfit": r.run.mean_lantern_misfit,
                "lantern_tripped_at": r.run.lantern_tripped_at,
            })
        })
        .collect();
    let ms = study.stage_ms();
    let summary = json!({
        "runs": runs,
        "ms_per_frame": {
            "turbulence": ms.turbulence, "dm": ms.dm, "pyramid": ms.pyramid, "lantern": ms.lantern,
            "reconstruction": ms.reconstruction, "strehl": ms.strehl, "total": ms.total(),
        },
        "pyramid_calibration_s": study.calibration_s,
        "pyramid_signals": study.signals,
        "scenario": scenario,
    });
    let path = out.join("summary.json");
    let text = serde_json::to_string_pretty(&summary).expect("the summary serialises");
    std::fs::write(&path, text).map_err(|e| CliError::io(&path, e))?;
    let dt_s = 1.0 / scenario.control.loop_rate_hz;
    let titles: Vec<String> = scenario
        .turbulence
        .d_over_r0
        .iter()
        .map(|&d| d_over_r0_label(scenario, d))
        .collect();
    let panels: Vec<(LineAxes, Vec<Series>)> = scenario
        .turbulence
        .d_over_r0
        .iter()
        .zip(&titles)
        .map(|(&d, title)| {
            // One series per configuration, in the order of the eventual-Strehl plot, so that a
            // configuration keeps its colour in both.
            let series = configs
                .iter()
                .map(|c| Series {
                    name: c.clone(),
                    points: study
                        .runs
                        .iter()
                        .find(|r| &r.config == c && r.d_over_r0 == d)
                        .map(|r| {
                            r.run
                                .strehl
                                .iter()
                                .enumerate()
                                .map(|(i, &s)| (i as f64 * dt_s, s))
                                .collect()
                        })
                        .unwrap_or_default(),
                })
                .collect();
            (
                LineAxes {
                    title,
                    x_label: "time (s)",
                    y_label: "Strehl",
                    log_y: false,
                },
                series,
            )
        })
        .collect();
    line_panels(
        &out.join("strehl_vs_time.png"),
        "Strehl at the lantern's entrance",
        &panels,
        2,
        PanelStyle::Legend,
    )?;
    let series: Vec<Series> = configs
        .iter()
        .map(|c| Series {
            name: c.clone(),
            points: scenario
                .turbulence
                .d_over_r0
                .iter()
                .filter_map(|&d| study.eventual(c, d).map(|s| (d, s)))
                .collect(),
        })
        .collect();
    let x_label = format!("D/r0 at {:.0} nm", scenario.turbulence.r0_wavelength_m * 1e9);
    line_plot(
        &out.join("eventual_strehl.png"),
        &LineAxes {
            title: "Eventual Strehl (mean of the last 400 frames)",
            x_label: &x_label,
            y_label: "Strehl",
            log_y: false,
        },
        &series,
    )
}

/// `D/r0 = d`, with where it is given and its value at the sensing wavelength when they differ.
fn d_over_r0_label(scenario: &Scenario, d: f64) -> String {
    match scenario.turbulence.d_over_r0_at_sensing(&scenario.telescope, d) {
        Ok(s) if (s - d).abs() > 1e-9 * d => format!(
            "D/r0 = {d} at {:.0} nm ({s:.1} at {:.0} nm)",
            scenario.turbulence.r0_wavelength_m * 1e9,
            scenario.telescope.wavelength_m * 1e9
        ),
        _ => format!("D/r0 = {d}"),
    }
}

/// The scenario with the command line's overrides.
pub fn scenario_with(args: &LoopArgs) -> Result<Scenario, CliError> {
    let mut scenario = Scenario::load(&args.config)?;
    if let Some(d) = &args.dr0 {
        scenario.turbulence.d_over_r0 = d.clone();
    }
    if let Some(w) = args.r0_wavelength_m {
        scenario.turbulence.r0_wavelength_m = w;
    }
    if let Some(p) = args.lantern_photons {
        scenario.lantern.photons = Some(p);
    }
    if let Some(f) = args.frames {
        scenario.control.frames = f;
    }
    // Recorded in summary.json's scenario.
    if let Some(m) = &args.model {
        scenario.lantern.model = Some(m.clone());
    }
    if let Some(n) = &args.net {
        scenario.lantern.network = Some(n.clone());
    }
    scenario
        .validate()
        .map_err(|e| CliError::Usage(format!("{}: {e}", args.config.display())))?;
    Ok(scenario)
}

pub fn run(args: &LoopArgs) -> Result<(), CliError> {
    let scenario = scenario_with(args)?;
    let model = scenario_lantern(&scenario, args.model.as_deref())?;
    let net_path = args.net.clone().or_else(|| scenario.lantern.network.clone());
    let network = load_optional_network(net_path.as_deref(), &model)?;
    let study = study(&scenario, model, network.as_ref(), &args.configs, args.seed)?;
    write_study(&args.out, &scenario, &args.configs, &study)?;
    for d in &scenario.turbulence.d_over_r0 {
        let row: Vec<String> = args
            .configs
            .iter()
            .filter_map(|c| study.eventual(c, *d).map(|s| format!("{c} {s:.3}")))
            .collect();
        println!("{}: eventual Strehl {}", d_over_r0_label(&scenario, *d), row.join(", "));
    }
    let ms = study.stage_ms();
    println!(
        "per frame: {:.2} ms (turbulence {:.2}, DM {:.2}, pyramid {:.2}, lantern {:.2}, reconstruction {:.2}, Strehl {:.2}); pyramid interaction matrix {:.1} s",
        ms.total(),
        ms.turbulence,
        ms.dm,
        ms.pyramid,
        ms.lantern,
        ms.reconstruction,
        ms.strehl,
        study.calibration_s
    );
    println!("wrote {}", args.out.display());
    Ok(())
}
