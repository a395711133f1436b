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
use lantern_loop::scenario::{NetworkAtPhotons, repeated_photon_level};
use lantern_loop::turbulence::InfinitePhaseScreen;
use lantern_loop::{
    AoSystem, Configuration, DRIFT_WINDOW_FRAMES, GradientStart, Latency, LoopRun, PhotonBudget, Scenario, StageTimes,
    eventual_strehl, strehl_drift,
};
use lantern_model::model_file::load_model;
use lantern_model::{Injection, LanternModel, PortFlux, Reconstructor};
use rayon::prelude::*;
use serde_json::json;

use crate::cli_error::CliError;
use crate::commands::analyze::{Methods, with_reconstructors};
use crate::commands::loop_matrix::Matrix;
use crate::commands::model::build_ideal;
use crate::commands::nn::{load_network, load_optional_network};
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
    /// The lantern that makes the ports (.npz), when it is not `--model`: a bench or BPM lantern
    /// against its fitted model, so the loop is not tested on its own model's ports.
    #[arg(long)]
    pub truth_model: Option<PathBuf>,
    /// Network weights for `nn` (and the gradient solver's warm start with
    /// `lantern.gradient_start = "network"`), instead of the scenario's.
    #[arg(long)]
    pub net: Option<PathBuf>,
    /// A network for one photon level, `PHOTONS=NET.npz` (repeat for several; e.g. `--net-at
    /// 50=net50.npz` from `lantern nn train --flux-matched --photons 50`): the `nn` configuration
    /// at that level reads it (and the gradient solve starts from it there with
    /// `lantern.gradient_start = "network"`), the other levels `--net`. Adds to the scenario's
    /// `lantern.networks_at_photons`, replacing the same level's.
    #[arg(long = "net-at", value_parser = parse_network_at)]
    pub net_at: Vec<NetworkAtPhotons>,
    /// Seed of the turbulence (one stream per D/r0) and of the lantern's photon draws.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Several seeds, each a full run of every D/r0 and configuration (the matrix in matrix.csv).
    #[arg(long, value_delimiter = ',', conflicts_with = "seed")]
    pub seeds: Option<Vec<u64>>,
    /// Photons per frame into the lantern (Poisson noise on its ports), or a list of levels, `inf`
    /// for noise free (e.g. `inf,1000,200,50`; default: the scenario's, noise free).
    #[arg(long, value_delimiter = ',', value_parser = parse_photons)]
    pub lantern_photons: Option<Vec<PhotonLevel>>,
    /// The lantern's share, in (0, 1), of one photon budget split with the pyramid (default: the
    /// scenario's `lantern.photon_share`): at each finite photon level the pyramid counts photons
    /// too, the level times (1 - share) / share beside the lantern and the level / share alone.
    #[arg(long)]
    pub photon_share: Option<f64>,
    /// Also run the pyramid alone with its DM's tip started 1e-6 rad away, the loop's own
    /// sensitivity (`loop_sensitivity` in summary.json): what one run cannot resolve. Always done
    /// with several seeds or photon levels.
    #[arg(long)]
    pub sensitivity: bool,
    /// Output folder.
    #[arg(long)]
    pub out: PathBuf,
}

/// Photons per frame into the lantern; `None`: noise free.
pub type PhotonLevel = Option<f64>;

/// `--lantern-photons`: a count > 0, or `inf` (noise free).
fn parse_photons(s: &str) -> Result<PhotonLevel, String> {
    match s.trim() {
        "inf" => Ok(None),
        t => match t.parse::<f64>() {
            Ok(p) if p.is_finite() && p > 0.0 => Ok(Some(p)),
            _ => Err(format!("`{s}`: expected photons per frame > 0, or inf (noise free)")),
        },
    }
}

/// `inf` or the count, as the tables write a photon level.
pub fn photons_label(p: PhotonLevel) -> String {
    p.map_or("inf".into(), |p| format!("{p}"))
}

/// The networks a loop study reads: one for every photon level, and others for given levels
/// (each trained at its level, `lantern nn train --photons`).
#[derive(Clone, Copy, Default)]
pub struct LoopNetworks<'a> {
    pub default: Option<&'a NeuralReconstructor>,
    /// `(photons a frame, network)`: the network of that level.
    pub at_photons: &'a [(f64, NeuralReconstructor)],
}

impl<'a> LoopNetworks<'a> {
    /// One network for every level.
    pub fn single(network: Option<&'a NeuralReconstructor>) -> Self {
        Self {
            default: network,
            at_photons: &[],
        }
    }

    /// The network that reads the ports at `level`: its own, else the default.
    pub fn for_level(&self, level: PhotonLevel) -> Option<&'a NeuralReconstructor> {
        level
            .and_then(|p| self.at_photons.iter().find(|(l, _)| *l == p).map(|(_, n)| n))
            .or(self.default)
    }
}

/// `--net-at P=PATH`: photons a frame > 0 and a network file.
fn parse_network_at(s: &str) -> Result<NetworkAtPhotons, String> {
    let (photons, path) = s
        .split_once('=')
        .ok_or_else(|| format!("`{s}`: expected PHOTONS=NETWORK.npz"))?;
    match photons.trim().parse::<f64>() {
        Ok(p) if p.is_finite() && p > 0.0 && !path.is_empty() => Ok(NetworkAtPhotons {
            photons: p,
            network: PathBuf::from(path),
        }),
        _ => Err(format!(
            "`{s}`: expected PHOTONS=NETWORK.npz with photons per frame > 0"
        )),
    }
}

/// Whether one of `configs` reads a network: `nn`, or `gradient` started from the network's
/// reading (`lantern.gradient_start = "network"`).
fn reads_network(scenario: &Scenario, configs: &[String]) -> bool {
    let from_network = scenario.lantern.gradient_start == GradientStart::Network;
    configs.iter().any(|c| c == "nn" || (c == "gradient" && from_network))
}

/// One finished run.
pub struct RunSummary {
    pub config: String,
    pub d_over_r0: f64,
    pub seed: u64,
    pub lantern_photons: PhotonLevel,
    pub run: LoopRun,
}

/// The name under which a matrix runs the pyramid alone perturbed.
pub const PERTURBED_SINGLE: &str = "single-perturbed";

/// The tip (radians) by which the perturbed pyramid alone starts away from a flat DM
/// ([`ControlSpec::initial_tip_rad`]).
pub const PERTURBATION_RAD: f64 = 1e-6;

/// What a study measured.
pub struct LoopStudy {
    pub runs: Vec<RunSummary>,
    /// With several seeds or photon levels, the pyramid alone with its DM's tip started
    /// [`PERTURBATION_RAD`] further on each seed and D/r0: the loop's own sensitivity, against
    /// which the matrix reads every difference (`loop_matrix`).
    pub perturbed: Vec<RunSummary>,
    pub calibration_s: f64,
    pub signals: usize,
}

impl LoopStudy {
    /// Eventual Strehl of `config` at `d_over_r0`, with the first seed and photon level.
    pub fn eventual(&self, config: &str, d_over_r0: f64) -> Option<f64> {
        self.runs
            .iter()
            .find(|r| r.config == config && r.d_over_r0 == d_over_r0)
            .map(|r| eventual_strehl(&r.run.strehl))
    }

    /// What the guards did in the run of `config` at `d_over_r0` (the first seed and photon
    /// level), e.g. `flux guard tripped at frame 149 (pyramid alone after); range guard 12
    /// frames`; `None` when no guard acted.
    pub fn guard_note(&self, config: &str, d_over_r0: f64) -> Option<String> {
        let run = &self
            .runs
            .iter()
            .find(|r| r.config == config && r.d_over_r0 == d_over_r0)?
            .run;
        guard_note(run)
    }

    /// The real-time path's latency of `config` over every frame from `lantern_start_frame` of
    /// all its runs (a pyramid-alone run that serves several photon levels counts once for each,
    /// which leaves its order statistics as they are).
    pub fn realtime(&self, config: &str) -> Option<Latency> {
        let times: Vec<f64> = self
            .runs
            .iter()
            .filter(|r| r.config == config)
            .flat_map(|r| r.run.realtime_s.iter().copied())
            .collect();
        Latency::of_seconds(&times)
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

/// What the guards did in `run`, in words; `None` when none acted.
pub fn guard_note(run: &LoopRun) -> Option<String> {
    let g = run.guard_frames;
    let mut parts = Vec::new();
    if let Some(frame) = run.lantern_tripped_at {
        parts.push(format!("flux guard tripped at frame {frame} (pyramid alone after)"));
    }
    for (name, frames) in [("range", g.range), ("misfit", g.misfit)] {
        if frames > 0 {
            let plural = if frames == 1 { "" } else { "s" };
            parts.push(format!("{name} guard set the lantern aside on {frames} frame{plural}"));
        }
    }
    (!parts.is_empty()).then(|| parts.join("; "))
}

/// Runs the study of `scenario` for `configs`, the lantern `model` with an optional `network`:
/// every D/r0 and configuration for each seed (its turbulence and photon draws) and each lantern
/// photon level, the pyramid calibrated once; with `measure_sensitivity`, or several seeds or
/// photon levels, also the pyramid alone perturbed ([`PERTURBATION_RAD`]) on each seed and D/r0.
pub fn study(
    scenario: &Scenario,
    model: LanternModel,
    networks: LoopNetworks,
    configs: &[String],
    seeds: &[u64],
    photon_levels: &[PhotonLevel],
    measure_sensitivity: bool,
) -> Result<LoopStudy, CliError> {
    if seeds.is_empty() || photon_levels.is_empty() {
        return Err(CliError::Usage(
            "--seeds and --lantern-photons need at least one value".into(),
        ));
    }
    if (1..seeds.len()).any(|i| seeds[..i].contains(&seeds[i])) {
        return Err(CliError::Usage(format!("--seeds {seeds:?}: a seed is repeated")));
    }
    if (1..photon_levels.len()).any(|i| photon_levels[..i].contains(&photon_levels[i])) {
        return Err(CliError::Usage("--lantern-photons: a photon level is repeated".into()));
    }
    if scenario.lantern.photon_share.is_some() && photon_levels.iter().all(Option::is_none) {
        return Err(CliError::Usage(
            "lantern.photon_share (--photon-share) splits a photon budget: give a finite photon level (--lantern-photons or lantern.photons)"
                .into(),
        ));
    }
    if seeds.len() * photon_levels.len() > 1 && !configs.iter().any(|c| c == "single") {
        return Err(CliError::Usage(
            "--seeds / --lantern-photons lists compare each configuration with the pyramid alone: add `single` to --configs"
                .into(),
        ));
    }
    for c in configs {
        if !CONFIGURATIONS.contains(&c.as_str()) {
            return Err(CliError::Usage(format!(
                "--configs: unknown configuration `{c}`, expected some of {}",
                CONFIGURATIONS.join(",")
            )));
        }
    }
    let gradient_from_network = scenario.lantern.gradient_start == GradientStart::Network;
    if reads_network(scenario, configs) {
        if let Some(&level) = photon_levels.iter().find(|&&p| networks.for_level(p).is_none()) {
            let reader = if configs.iter().any(|c| c == "nn") {
                "the `nn` configuration"
            } else {
                "lantern.gradient_start = \"network\""
            };
            return Err(CliError::Usage(format!(
                "{reader} needs trained weights at {} photons a frame: --net W.npz or lantern.network in the scenario, or --net-at P=W.npz or lantern.networks_at_photons for the level (`lantern nn train --flux-matched`)",
                photons_label(level)
            )));
        }
        if let Some((p, _)) = networks
            .at_photons
            .iter()
            .find(|(p, _)| !photon_levels.contains(&Some(*p)))
        {
            return Err(CliError::Usage(format!(
                "a network is given at {p} photons a frame (--net-at or lantern.networks_at_photons) but no photon level of the study is {p}: --lantern-photons"
            )));
        }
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
    if let Some(path) = &scenario.lantern.truth_model {
        lantern = lantern.with_truth(&load_model(path)?)?;
    }
    let ncpa = scenario.ncpa.phase(&pupil)?;
    // In the loop the lantern also sees the pyramid's high-order residual, which no sensed-mode
    // screen fits: the misfit is never zero, and extra starts would be tried on every frame (so
    // no seed reaches the reconstructors).
    let flux = if scenario.lantern.normalise_flux {
        PortFlux::Matched
    } else {
        PortFlux::Absolute
    };
    let mut all_networks = networks
        .default
        .into_iter()
        .chain(networks.at_photons.iter().map(|(_, n)| n));
    if flux.is_matched() && all_networks.any(|net| net.matched_flux().is_none()) {
        return Err(CliError::Usage(
            "the network reads absolute port intensities but the loop feeds them scaled to the flat flux (lantern.normalise_flux): train it with `lantern nn train --flux-matched`"
                .into(),
        ));
    }
    // The loop's gradient solve is local, from its warm start near the closed-loop residual
    // (`lantern.gradient_start`): no extra starts and no twin image, which doubles its latency
    // (docs/closed-loop.md).
    let methods = Methods {
        starts: 0,
        twin_image: false,
        seed: seeds[0],
        network: None,
        gradient_from_network,
        gs: GsArgs::default(),
        flux,
        noise_photons: None,
    };
    let cells: Vec<(u64, PhotonLevel)> = seeds
        .iter()
        .flat_map(|&s| photon_levels.iter().map(move |&p| (s, p)))
        .collect();
    // A matrix also runs the pyramid alone perturbed, to measure the loop's own sensitivity.
    let perturbed_name = PERTURBED_SINGLE.to_string();
    let matrix_configs: Vec<&String> = if measure_sensitivity || cells.len() > 1 {
        configs.iter().chain([&perturbed_name]).collect()
    } else {
        configs.iter().collect()
    };
    let jobs: Vec<(f64, &String)> = scenario
        .turbulence
        .d_over_r0
        .iter()
        .flat_map(|&d| matrix_configs.iter().map(move |&c| (d, c)))
        .collect();
    let frames = scenario.control.frames as u64;
    let progress = progress_bar("closed loop", frames * (jobs.len() * cells.len()) as u64);
    let mut runs = Vec::with_capacity(jobs.len() * cells.len());
    // One system a seed and photon level (the optics shared, the lantern's draws its own, the
    // reconstructors told its photons); within it every D/r0 and configuration in parallel.
    for &(seed, photons) in &cells {
        let methods = Methods {
            network: networks.for_level(photons),
            noise_photons: photons.filter(|_| scenario.lantern.gradient_noise_stop),
            ..methods
        };
        let cell_runs = with_reconstructors(lantern.model(), methods, |reconstructors| {
            let pick = |name: &str| -> Option<&dyn Reconstructor> {
                reconstructors.iter().copied().find(|r| r.name() == name)
            };
            let mut cell_lantern = lantern.clone();
            if let Some(p) = photons {
                cell_lantern = cell_lantern.with_photon_noise(p, stream_seed(seed, "lantern photons"))?;
            }
            let mut system = AoSystem::new(
                pupil.clone(),
                dm.clone(),
                ModulatedPyramid::new(&pupil, scenario.pyramid)?,
                pyramid_reconstructor.clone(),
                cell_lantern,
                ncpa.clone(),
            )?;
            if let (Some(p), Some(share)) = (photons, scenario.lantern.photon_share) {
                let budget = PhotonBudget::new(p, share)?;
                system = system.with_photon_budget(budget, stream_seed(seed, "pyramid photons"))?;
            }
            let cell_runs = jobs
                .par_iter()
                .map(|&(d_over_r0, name)| {
                    // The pyramid alone does not see the lantern: its run at an earlier photon
                    // level of this seed serves them all, unless the level is a budget it shares.
                    let pyramid_alone =
                        (name == "single" || *name == perturbed_name) && scenario.lantern.photon_share.is_none();
                    let earlier = runs.iter().find(|r: &&RunSummary| {
                        pyramid_alone && &r.config == name && r.seed == seed && r.d_over_r0 == d_over_r0
                    });
                    if let Some(r) = earlier {
                        progress.inc(frames);
                        return Ok(RunSummary {
                            config: name.clone(),
                            d_over_r0,
                            seed,
                            lantern_photons: photons,
                            run: r.run.clone(),
                        });
                    }
                    let mut control = scenario.control;
                    let config = match name.as_str() {
                        "single" => Configuration::Single,
                        PERTURBED_SINGLE => {
                            control.initial_tip_rad += PERTURBATION_RAD;
                            Configuration::Single
                        }
                        other => Configuration::Multi(pick(other).expect("every configuration has a reconstructor")),
                    };
                    let spec = scenario.turbulence.screen(&scenario.telescope, d_over_r0)?;
                    let screen =
                        InfinitePhaseScreen::new(&spec, stream_seed(seed, &format!("turbulence D/r0 = {d_over_r0}")))?;
                    let run = system.run(screen, config, &control, &|| progress.inc(1))?;
                    Ok(RunSummary {
                        config: name.clone(),
                        d_over_r0,
                        seed,
                        lantern_photons: photons,
                        run,
                    })
                })
                .collect::<Result<Vec<_>, lantern_loop::LoopError>>()?;
            Ok(cell_runs)
        })?;
        runs.extend(cell_runs);
    }
    progress.finish_and_clear();
    let (perturbed, runs) = runs.into_iter().partition(|r| r.config == PERTURBED_SINGLE);
    Ok(LoopStudy {
        runs,
        perturbed,
        calibration_s,
        signals,
    })
}

/// Writes `strehl.csv`, `matrix.csv`, `matrix_cells.csv` (with several seeds), `summary.json`,
/// `strehl_vs_time.png`, `eventual_strehl.png` and `matrix.png`. The perturbed pyramid alone's
/// runs are kept only as their eventual Strehl, in `matrix.csv`. Returns the study's matrix.
pub fn write_study(out: &Path, scenario: &Scenario, configs: &[String], study: &LoopStudy) -> Result<Matrix, CliError> {
    std::fs::create_dir_all(out).map_err(|e| CliError::io(out, e))?;
    let mut csv = String::from("frame,config,d_over_r0,seed,lantern_photons,strehl\n");
    for r in &study.runs {
        let photons = photons_label(r.lantern_photons);
        for (frame, s) in r.run.strehl.iter().enumerate() {
            csv += &format!("{frame},{},{},{},{photons},{s:.6}\n", r.config, r.d_over_r0, r.seed);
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
                "seed": r.seed,
                "lantern_photons": r.lantern_photons,
                "pyramid_photons": r.run.pyramid_photons,
                "d_over_r0_at_sensing": scenario.turbulence.d_over_r0_at_sensing(&scenario.telescope, r.d_over_r0).ok(),
                "eventual_strehl": eventual_strehl(&r.run.strehl),
                "strehl_drift": strehl_drift(&r.run.strehl, scenario.control.lantern_start_frame),
                "frames": r.run.strehl.len(),
                "lantern_frames": r.run.lantern_frames,
                "mean_lantern_misfit": r.run.mean_lantern_misfit,
                "lantern_tripped_at": r.run.lantern_tripped_at,
                "guard_frames": r.run.guard_frames,
                "guards": guard_note(&r.run),
                "realtime_us": Latency::of_seconds(&r.run.realtime_s),
            })
        })
        .collect();
    let ms = study.stage_ms();
    let matrix = Matrix::of(study);
    super::loop_matrix::write_csv(&out.join("matrix.csv"), &matrix)?;
    if matrix.stats.iter().any(|s| s.seeds > 1) {
        super::loop_matrix::write_cell_csv(&out.join("matrix_cells.csv"), &matrix)?;
    }
    super::loop_matrix::plot(&out.join("matrix.png"), scenario, configs, &matrix)?;
    let summary = json!({
        "runs": runs,
        "matrix": super::loop_matrix::summary(&matrix),
        "ms_per_frame": {
            "turbulence": ms.turbulence, "dm": ms.dm, "pyramid": ms.pyramid, "lantern": ms.lantern,
            "reconstruction": ms.reconstruction, "strehl": ms.strehl, "total": ms.total(),
        },
        "realtime_us": configs
            .iter()
            .map(|c| (c.clone(), json!(study.realtime(c))))
            .collect::<serde_json::Map<_, _>>(),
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
            // One series per configuration, each in its own colour in every plot.
            let series = configs
                .iter()
                .map(|c| Series {
                    name: match study.guard_note(c, d) {
                        Some(note) => format!("{c}: {note}"),
                        None => c.clone(),
                    },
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
    // With several seeds or photon levels, the time series and the eventual Strehls plotted are
    // the first's; matrix.png holds them all.
    let first = match study.runs.first() {
        Some(r)
            if study
                .runs
                .iter()
                .any(|o| o.seed != r.seed || o.lantern_photons != r.lantern_photons) =>
        {
            format!(
                " (seed {}, lantern photons {})",
                r.seed,
                photons_label(r.lantern_photons)
            )
        }
        _ => String::new(),
    };
    line_panels(
        &out.join("strehl_vs_time.png"),
        &format!("Strehl at the lantern's entrance{first}"),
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
            title: &format!(
                "Eventual Strehl (mean of the last {} frames){first}",
                lantern_loop::eventual_frames(scenario.control.frames)
            ),
            x_label: &x_label,
            y_label: "Strehl",
            log_y: false,
        },
        &series,
    )?;
    Ok(matrix)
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
    // The first level is the scenario's (recorded in summary.json's scenario).
    if let Some(&p) = args.lantern_photons.as_ref().and_then(|l| l.first()) {
        scenario.lantern.photons = p;
    }
    if let Some(share) = args.photon_share {
        scenario.lantern.photon_share = Some(share);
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
    if let Some(t) = &args.truth_model {
        scenario.lantern.truth_model = Some(t.clone());
    }
    if let Some(photons) = repeated_photon_level(&args.net_at) {
        return Err(CliError::Usage(format!(
            "--net-at: the photon level {photons} is given twice"
        )));
    }
    for at in &args.net_at {
        let networks = &mut scenario.lantern.networks_at_photons;
        networks.retain(|n| n.photons != at.photons);
        networks.push(at.clone());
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
    // Loaded only where a configuration reads them.
    let per_level: &[NetworkAtPhotons] = if reads_network(&scenario, &args.configs) {
        &scenario.lantern.networks_at_photons
    } else {
        &[]
    };
    let at_photons = per_level
        .iter()
        .map(|n| {
            let network = load_network(&n.network, &model)?;
            match network.training_photons() {
                Some(trained) if trained != n.photons => Err(CliError::Usage(format!(
                    "{}: trained at {trained} photons a frame but given for {} (--net-at or lantern.networks_at_photons)",
                    n.network.display(),
                    n.photons
                ))),
                _ => Ok((n.photons, network)),
            }
        })
        .collect::<Result<Vec<_>, CliError>>()?;
    let seeds = args.seeds.clone().unwrap_or_else(|| vec![args.seed]);
    let photons = args
        .lantern_photons
        .clone()
        .unwrap_or_else(|| vec![scenario.lantern.photons]);
    let study = study(
        &scenario,
        model,
        LoopNetworks {
            default: network.as_ref(),
            at_photons: &at_photons,
        },
        &args.configs,
        &seeds,
        &photons,
        args.sensitivity,
    )?;
    let written = write_study(&args.out, &scenario, &args.configs, &study)?;
    let matrix = super::loop_matrix::summary(&written);
    if seeds.len() * photons.len() > 1 {
        println!("seed {}, lantern photons {}:", seeds[0], photons_label(photons[0]));
    }
    if let (Some(share), Some(p)) = (scenario.lantern.photon_share, photons[0]) {
        let budget = PhotonBudget::new(p, share)?;
        println!(
            "one photon budget of {} a frame: the lantern {p}, the pyramid {} beside it and {} alone",
            budget.total(),
            budget.pyramid_photons(true),
            budget.pyramid_photons(false)
        );
    }
    for d in &scenario.turbulence.d_over_r0 {
        let row: Vec<String> = args
            .configs
            .iter()
            .filter_map(|c| study.eventual(c, *d).map(|s| format!("{c} {s:.3}")))
            .collect();
        println!("{}: eventual Strehl {}", d_over_r0_label(&scenario, *d), row.join(", "));
        for c in &args.configs {
            if let Some(note) = study.guard_note(c, *d) {
                println!("  {c}: {note}");
            }
        }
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
    println!(
        "real-time path a frame from frame {} (both reconstructions, guards, filters, integrator; the runs share the cores):",
        scenario.control.lantern_start_frame
    );
    for c in &args.configs {
        if let Some(l) = study.realtime(c) {
            println!(
                "  {c}: median {:.0} us, 95th percentile {:.0} us, max {:.0} us",
                l.median_us, l.p95_us, l.max_us
            );
        }
    }
    let worst = matrix["worst_difference"]
        .as_f64()
        .map_or_else(|| "none".to_string(), |w| format!("{w:+.3}"));
    println!(
        "matrix ({} seeds x {} photon levels): {} of {} multi-WFS runs end more than {} below the pyramid alone \
         (worst difference {}), {} with a guard trip (matrix.csv, matrix.png)",
        seeds.len(),
        photons.len(),
        matrix["below_single"],
        matrix["compared_with_single"],
        super::loop_matrix::LOSS_TOLERANCE,
        worst,
        matrix["with_guard_trip"]
    );
    if !written.sensitivity.is_empty() {
        let rms: Vec<String> = written
            .sensitivity
            .iter()
            .map(|s| match s.pyramid_photons {
                Some(p) => format!(
                    "{:.3} at D/r0 = {:?} (pyramid {p} photons)",
                    s.rms_difference, s.d_over_r0
                ),
                None => format!("{:.3} at D/r0 = {:?}", s.rms_difference, s.d_over_r0),
            })
            .collect();
        println!(
            "the loop's own sensitivity (the pyramid alone started 1e-6 rad away, RMS over seeds of its difference): {}; \
             {} runs below by more than {} plus twice it",
            rms.join(", "),
            matrix["below_single_beyond_sensitivity"],
            super::loop_matrix::LOSS_TOLERANCE
        );
        let losing: Vec<_> = written.stats.iter().filter(|s| s.loses() == Some(true)).collect();
        println!(
            "cells (configuration, photons, D/r0) whose mean over the seeds is below -{} by more than 2 standard errors: {} of {} (matrix_cells.csv)",
            super::loop_matrix::LOSS_TOLERANCE,
            losing.len(),
            written.stats.len()
        );
        for s in losing {
            println!(
                "  {} at {} photons, D/r0 = {:?}: mean {:+.3} (standard error {:.3})",
                s.config,
                photons_label(s.lantern_photons),
                s.d_over_r0,
                s.mean_difference,
                s.standard_error
            );
        }
    }
    print_pyramid_drift(&study, scenario.control.lantern_start_frame);
    println!("wrote {}", args.out.display());
    Ok(())
}

/// A pyramid-alone run whose Strehl falls by more than this from the frames after the loop has
/// settled to its eventual window is reported as drifting.
const DRIFT_REPORTED: f64 = 0.02;

/// Says how many pyramid-alone runs drift ([`strehl_drift`] below `-DRIFT_REPORTED` from
/// `settled_frame`), and the largest fall: their eventual Strehl, and every difference from
/// them, depends on the run's length.
fn print_pyramid_drift(study: &LoopStudy, settled_frame: usize) {
    let drifts: Vec<f64> = study
        .runs
        .iter()
        .filter(|r| r.config == "single")
        .filter_map(|r| strehl_drift(&r.run.strehl, settled_frame))
        .collect();
    let falling = drifts.iter().filter(|&&d| d < -DRIFT_REPORTED).count();
    if falling > 0 {
        let worst = drifts.iter().copied().fold(f64::INFINITY, f64::min);
        println!(
            "the pyramid alone is not stationary: in {falling} of {} runs its Strehl falls by more than {DRIFT_REPORTED} from frames \
             {settled_frame}..{} to the eventual window (by up to {:.3}; strehl_drift in summary.json; docs/closed-loop.md, \
             \"The pyramid alone drifts\")",
            drifts.len(),
            settled_frame + DRIFT_WINDOW_FRAMES,
            -worst
        );
    }
}
