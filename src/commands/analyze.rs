//! `lantern analyze`: the paper's reconstructor studies, for every reconstructor, as CSV and PNG.
//! `mixed`: residual wavefront RMS against input RMS on random mixtures of the model's modes (the
//! paper's draw: a uniform coefficient per mode, the vector rescaled to an RMS drawn uniformly from
//! [0, max]). `linearity`: each mode swept alone, injected against recovered for all modes.

use std::path::PathBuf;

use clap::{Args, Subcommand};
use lantern_calib::{LinearReconstructor, NeuralReconstructor, Regularisation, paper_draw};
use lantern_model::Reconstructor;
use lantern_model::gradient_retrieval::{GradientRetrieval, GradientSettings};
use lantern_model::model_file::load_model;
use lantern_model::{LanternModel, PortFlux};

use crate::cli_error::CliError;
use crate::commands::nn::load_optional_network;
use crate::commands::recon::GsArgs;
use crate::model_card::ModelCard;
use crate::plot::{LineAxes, PanelStyle, Series, line_panels, line_plot};
use lantern_model::zernike::noll_name;

#[derive(Subcommand)]
pub enum AnalyzeCommand {
    /// Residual RMS vs input RMS on random mixtures, every method.
    Mixed(MixedArgs),
    /// Each mode swept from -max to +max alone: injected vs recovered, every method.
    Linearity(LinearityArgs),
}

/// The reconstructors' options every study shares.
#[derive(Args)]
pub struct MethodArgs {
    /// Extra starts of the gradient solver.
    #[arg(long, default_value_t = GradientSettings::default().extra_starts)]
    pub starts: usize,
    /// Seed of the draws and of the gradient solver's extra starts.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Network weights (.npz of `lantern nn train`): the network is studied too.
    #[arg(long)]
    pub net: Option<PathBuf>,
    #[command(flatten)]
    pub gs: GsArgs,
}

#[derive(Args)]
pub struct LinearityArgs {
    #[arg(long)]
    pub model: PathBuf,
    #[arg(long)]
    pub out: PathBuf,
    /// Amplitudes per mode.
    #[arg(long, default_value_t = 41)]
    pub steps: usize,
    /// Largest amplitude (rad).
    #[arg(long, default_value_t = 1.0)]
    pub max_rad: f64,
    #[command(flatten)]
    pub methods: MethodArgs,
}

#[derive(Args)]
pub struct MixedArgs {
    #[arg(long)]
    pub model: PathBuf,
    #[arg(long)]
    pub out: PathBuf,
    /// Random mixtures.
    #[arg(long, default_value_t = 1000)]
    pub samples: usize,
    /// Largest input RMS (rad).
    #[arg(long, default_value_t = 1.0)]
    pub max_rms_rad: f64,
    /// Bins of input RMS in the table and plot.
    #[arg(long, default_value_t = 10)]
    pub bins: usize,
    #[command(flatten)]
    pub methods: MethodArgs,
}

/// Result of a mixed-mode study.
pub struct MixedStudy {
    /// `method,bin_low_rad,bin_high_rad,samples,residual_rms_rad` rows.
    pub csv: String,
    /// Residual RMS per bin, per method.
    pub series: Vec<Series>,
    /// `(method, residual RMS over all samples)`.
    pub overall: Vec<(String, f64)>,
}

/// Which reconstructors a study runs, beyond the linear and Gerchberg-Saxton ones.
#[derive(Clone, Copy)]
pub struct Methods<'a> {
    /// Extra starts of the gradient solver.
    pub starts: usize,
    /// Whether the gradient solver also starts from each local solution's twin image.
    pub twin_image: bool,
    /// Seed of those starts.
    pub seed: u64,
    /// A trained network: studied too, and the gradient solver's warm start when
    /// `gradient_from_network`.
    pub network: Option<&'a NeuralReconstructor>,
    /// Whether the gradient solver starts from the network's reading (when a network is given)
    /// rather than from the linear reconstructor's.
    pub gradient_from_network: bool,
    /// Gerchberg-Saxton's options.
    pub gs: GsArgs,
    /// How the linear and gradient reconstructors read the ports (Gerchberg-Saxton's iterations
    /// do not depend on their total flux; a network reads them as it was trained).
    pub flux: PortFlux,
    /// Photons a frame behind the ports, where the gradient solver stops once it explains them
    /// to within their Poisson noise ([`GradientSettings::noise_photons`]); `None`: it solves to
    /// convergence.
    pub noise_photons: Option<f64>,
}

/// Calls `f` with every reconstructor calibrated on `model` and reading the ports as
/// `methods.flux` says: linear, the network if given, Gerchberg-Saxton (from linear), gradient
/// (warm-started from the network if given and `methods.gradient_from_network`, else from linear).
pub fn with_reconstructors<T>(
    model: &LanternModel,
    methods: Methods,
    f: impl FnOnce(&[&dyn Reconstructor]) -> Result<T, CliError>,
) -> Result<T, CliError> {
    let linear =
        LinearReconstructor::calibrate_reading(model, 0.01, Regularisation::Cutoff { fraction: 1e-3 }, methods.flux)?;
    let settings = GradientSettings {
        extra_starts: methods.starts,
        twin_image: methods.twin_image,
        seed: methods.seed,
        flux: methods.flux,
        noise_photons: methods.noise_photons,
        ..GradientSettings::default()
    };
    let warm_start: &dyn Reconstructor = match methods.network {
        Some(network) if methods.gradient_from_network => network,
        _ => &linear,
    };
    let gradient = GradientRetrieval::new(model, settings, Some(warm_start));
    let gs = methods.gs.solver(model, &linear)?;
    match methods.network {
        Some(network) => f(&[&linear, network, &gs, &gradient]),
        None => f(&[&linear, &gs, &gradient]),
    }
}

/// Residual RMS of every reconstructor on the paper's draw, binned by input RMS.
pub fn mixed_study(
    model: &LanternModel,
    samples: usize,
    max_rms: f64,
    bins: usize,
    methods: Methods,
) -> Result<MixedStudy, CliError> {
    if samples == 0 || bins == 0 || max_rms.is_nan() || max_rms <= 0.0 {
        return Err(CliError::Usage(
            "--samples and --bins must be >= 1 and --max-rms-rad > 0".into(),
        ));
    }
    let m = model.n_modes();
    let truth = paper_draw(samples, m, max_rms, methods.seed)?;
    let intensities = model.intensities_batch(&truth);
    with_reconstructors(model, methods, |reconstructors| {
        mixed_of(reconstructors, m, &truth, &intensities, max_rms, bins)
    })
}

fn mixed_of(
    methods: &[&dyn Reconstructor],
    m: usize,
    truth: &[f64],
    intensities: &[f64],
    max_rms: f64,
    bins: usize,
) -> Result<MixedStudy, CliError> {
    let input_rms: Vec<f64> = truth
        .chunks_exact(m)
        .map(|c| c.iter().map(|v| v * v).sum::<f64>().sqrt())
        .collect();
    let width = max_rms / bins as f64;
    let mut study = MixedStudy {
        csv: "method,bin_low_rad,bin_high_rad,samples,residual_rms_rad\n".into(),
        series: Vec::new(),
        overall: Vec::new(),
    };
    for method in methods {
        let recovered = method.reconstruct_batch(intensities)?;
        let residual: Vec<f64> = recovered
            .chunks_exact(m)
            .zip(truth.chunks_exact(m))
            .map(|(a, b)| a.iter().zip(b).map(|(x, y)| (x - y).powi(2)).sum::<f64>())
            .collect();
        study.overall.push((
            method.name().to_string(),
            (residual.iter().sum::<f64>() / residual.len() as f64).sqrt(),
        ));
        let mut points = Vec::new();
        for b in 0..bins {
            let (lo, hi) = (b as f64 * width, (b + 1) as f64 * width);
            let members: Vec<f64> = residual
                .iter()
                .zip(&input_rms)
                .filter(|(_, r)| **r >= lo && **r < hi)
                .map(|(e, _)| *e)
                .collect();
            if members.is_empty() {
                continue;
            }
            let rms = (members.iter().sum::<f64>() / members.len() as f64).sqrt();
            study.csv += &format!("{},{lo},{hi},{},{rms}\n", method.name(), members.len());
            points.push((0.5 * (lo + hi), rms));
        }
        study.series.push(Series {
            name: method.name().into(),
            points,
        });
    }
    Ok(study)
}

/// The plot of a study.
pub fn plot_mixed(path: &std::path::Path, study: &MixedStudy) -> Result<(), CliError> {
    line_plot(
        path,
        &LineAxes {
            title: "Residual vs input wavefront RMS (random mixtures)",
            x_label: "input RMS (rad)",
            y_label: "residual RMS (rad)",
            log_y: true,
        },
        &study.series,
    )
}

/// Names of a model's modes from its card (`tip (Noll 2)`), else `mode k`.
pub fn mode_names(model_path: &std::path::Path, m: usize) -> Vec<String> {
    let nolls = ModelCard::load_beside(model_path)
        .map(|c| c.noll_modes)
        .filter(|n| n.len() == m);
    (0..m)
        .map(|k| match &nolls {
            Some(n) => format!("{} (Noll {})", noll_name(n[k]), n[k]),
            None => format!("mode {k}"),
        })
        .collect()
}

/// Injected against recovered coefficients of every mode swept alone: the CSV rows and one panel
/// grid per method.
pub fn linearity(
    model: &LanternModel,
    names: &[String],
    args: &LinearityArgs,
    network: Option<&NeuralReconstructor>,
) -> Result<(), CliError> {
    if args.steps < 2 || args.max_rad.is_nan() || args.max_rad <= 0.0 {
        return Err(CliError::Usage("--steps must be >= 2 and --max-rad > 0".into()));
    }
    let m = model.n_modes();
    let amplitudes: Vec<f64> = (0..args.steps)
        .map(|i| -args.max_rad + 2.0 * args.max_rad * i as f64 / (args.steps - 1) as f64)
        .collect();
    let mut injected = Vec::with_capacity(m * args.steps * m);
    for mode in 0..m {
        for &a in &amplitudes {
            injected.extend((0..m).map(|k| if k == mode { a } else { 0.0 }));
        }
    }
    let intensities = model.intensities_batch(&injected);
    std::fs::create_dir_all(&args.out).map_err(|e| CliError::io(&args.out, e))?;
    let header: Vec<String> = (0..m).map(|k| format!("recovered_{k}")).collect();
    let mut csv = format!("method,mode,injected_rad,{}\n", header.join(","));
    let methods = Methods {
        starts: args.methods.starts,
        twin_image: true,
        seed: args.methods.seed,
        network,
        gradient_from_network: true,
        gs: args.methods.gs,
        flux: PortFlux::Absolute,
        noise_photons: None,
    };
    with_reconstructors(model, methods, |reconstructors| {
        for method in reconstructors {
            let recovered = method.reconstruct_batch(&intensities)?;
            let titles: Vec<String> = (0..m).map(|mode| format!("{} injected", names[mode])).collect();
            let mut panels = Vec::new();
            for mode in 0..m {
                let rows = &recovered[mode * args.steps * m..(mode + 1) * args.steps * m];
                for (a, row) in amplitudes.iter().zip(rows.chunks_exact(m)) {
                    let values: Vec<String> = row.iter().map(|v| v.to_string()).collect();
                    csv += &format!("{},{mode},{a},{}\n", method.name(), values.join(","));
                }
                // The injected mode first (bold), then the cross-talk into the others.
                let order = std::iter::once(mode).chain((0..m).filter(move |&k| k != mode));
                let series = order
                    .map(|k| Series {
                        name: names[k].clone(),
                        points: amplitudes
                            .iter()
                            .zip(rows.chunks_exact(m))
                            .map(|(a, r)| (*a, r[k]))
                            .collect(),
                    })
                    .collect();
                panels.push((
                    LineAxes {
                        title: &titles[mode],
                        x_label: "injected (rad)",
                        y_label: "recovered (rad)",
                        log_y: false,
                    },
                    series,
                ));
            }
            let path = args.out.join(format!("linearity_{}.png", method.name()));
            line_panels(
                &path,
                &format!("Linearity, {} reconstructor", method.name()),
                &panels,
                3,
                PanelStyle::HighlightFirst,
            )?;
        }
        Ok(())
    })?;
    let path = args.out.join("linearity.csv");
    std::fs::write(&path, csv).map_err(|e| CliError::io(&path, e))
}

pub fn run(command: &AnalyzeCommand) -> Result<(), CliError> {
    let args = match command {
        AnalyzeCommand::Mixed(args) => args,
        AnalyzeCommand::Linearity(args) => {
            let model = load_model(&args.model)?;
            let network = load_optional_network(args.methods.net.as_deref(), &model)?;
            return linearity(
                &model,
                &mode_names(&args.model, model.n_modes()),
                args,
                network.as_ref(),
            );
        }
    };
    let model = load_model(&args.model)?;
    let network = load_optional_network(args.methods.net.as_deref(), &model)?;
    let methods = Methods {
        starts: args.methods.starts,
        twin_image: true,
        seed: args.methods.seed,
        network: network.as_ref(),
        gradient_from_network: true,
        gs: args.methods.gs,
        flux: PortFlux::Absolute,
        noise_photons: None,
    };
    let study = mixed_study(&model, args.samples, args.max_rms_rad, args.bins, methods)?;
    std::fs::create_dir_all(&args.out).map_err(|e| CliError::io(&args.out, e))?;
    let csv_path = args.out.join("mixed.csv");
    std::fs::write(&csv_path, &study.csv).map_err(|e| CliError::io(&csv_path, e))?;
    plot_mixed(&args.out.join("mixed.png"), &study)?;
    for (name, total) in &study.overall {
        println!(
            "{name}: residual RMS {total:.4e} rad over {} samples with input RMS in [0, {}] rad",
            args.samples, args.max_rms_rad
        );
    }
    Ok(())
}
