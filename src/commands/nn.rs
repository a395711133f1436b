//! `lantern nn train`: the paper's neural-network reconstructor trained on a lantern model
//! (48,000 frames of the paper's draw to train, 12,000 to test), with a progress bar, the weights
//! as `.npz`, and the loss curve as CSV and PNG beside them.

use std::path::{Path, PathBuf};

use clap::{Args, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};
use lantern_calib::{EpochRecord, FrameSet, NeuralReconstructor, TrainingSettings, stream_seed, train_network};
use lantern_model::model_file::load_model;
use lantern_model::{LanternModel, PortFlux, Reconstructor};

use crate::cli_error::CliError;
use crate::plot::{LineAxes, Series, line_plot};

#[derive(Subcommand)]
pub enum NnCommand {
    /// Train the network on simulated frames of a lantern model.
    Train(TrainArgs),
}

#[derive(Args)]
pub struct TrainArgs {
    /// Lantern model (.npz).
    #[arg(long)]
    pub model: PathBuf,
    /// Weights (.npz); the loss curve goes beside it (.loss.csv, .loss.png).
    #[arg(long)]
    pub out: PathBuf,
    /// Training frames (the paper's: 48,000).
    #[arg(long, default_value_t = 48_000)]
    pub samples: usize,
    /// Test frames (the paper's: 12,000).
    #[arg(long, default_value_t = 12_000)]
    pub test_samples: usize,
    /// Largest RMS of the paper's draw (rad).
    #[arg(long, default_value_t = 1.0)]
    pub max_rms_rad: f64,
    /// Hidden layer widths (the paper's: 2000,100).
    #[arg(long, value_delimiter = ',', default_values_t = TrainingSettings::default().hidden)]
    pub hidden: Vec<usize>,
    #[arg(long, default_value_t = TrainingSettings::default().epochs)]
    pub epochs: usize,
    #[arg(long, default_value_t = TrainingSettings::default().batch_size)]
    pub batch_size: usize,
    /// Adam's learning rate at the first epoch; it decays geometrically to --final-lr.
    #[arg(long, default_value_t = TrainingSettings::default().learning_rate)]
    pub lr: f64,
    #[arg(long, default_value_t = TrainingSettings::default().final_learning_rate)]
    pub final_lr: f64,
    /// L2 penalty on the weights (0: plain Adam, the paper's).
    #[arg(long, default_value_t = TrainingSettings::default().weight_decay)]
    pub weight_decay: f64,
    /// Seed of the frames, the initial weights and the shuffling.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Train on the ports' shape: every frame scaled to the flat model's total flux, as the closed
    /// loop feeds its reconstructors (the network then scales any frame so before reading it).
    #[arg(long)]
    pub flux_matched: bool,
    /// Photon noise on the training and test frames: Poisson counts of this many photons a frame
    /// into the focal plane, as `lantern loop --lantern-photons` puts on the ports (default: noise
    /// free, as the paper). A network trained noise free reads low-flux ports far from its
    /// training set.
    #[arg(long)]
    pub photons: Option<f64>,
}

/// A trained network and how it did.
pub struct Trained {
    pub network: NeuralReconstructor,
    pub history: Vec<EpochRecord>,
    /// Residual RMS (rad) on the test frames.
    pub test_rms_rad: f64,
}

/// Trains on `model` as `args` says, with a progress bar, and writes weights and loss curve.
pub fn train(model: &LanternModel, args: &TrainArgs) -> Result<Trained, CliError> {
    if args.samples == 0 || args.test_samples == 0 {
        return Err(CliError::Usage("--samples and --test-samples must be >= 1".into()));
    }
    // Training and test frames from their own streams of the seed: disjoint from each other and
    // from the frames `lantern analyze` draws with the same seed.
    let train_seed = stream_seed(args.seed, "nn training frames");
    let flux = if args.flux_matched {
        PortFlux::Matched
    } else {
        PortFlux::Absolute
    };
    let simulate =
        |samples, seed| FrameSet::simulate_reading(model, samples, args.max_rms_rad, seed, flux, args.photons);
    let train_frames = simulate(args.samples, train_seed)?;
    let test_frames = simulate(args.test_samples, stream_seed(args.seed, "nn test frames"))?;
    let settings = TrainingSettings {
        hidden: args.hidden.clone(),
        epochs: args.epochs,
        batch_size: args.batch_size,
        learning_rate: args.lr,
        final_learning_rate: args.final_lr,
        weight_decay: args.weight_decay,
        seed: args.seed,
    };
    let bar = ProgressBar::new(args.epochs as u64);
    bar.set_style(
        ProgressStyle::with_template("nn {bar:30} {pos}/{len} epochs ({elapsed}, eta {eta}) {msg}")
            .expect("a valid template"),
    );
    let (network, history) = train_network(&train_frames, &test_frames, &settings, |record| {
        bar.set_message(format!(
            "train {:.3e} rad, test {:.3e} rad",
            record.train_rms_rad, record.test_rms_rad
        ));
        bar.inc(1);
    })?;
    bar.finish();
    let network = match args.photons {
        Some(photons) => network.with_training_photons(photons)?,
        None => network,
    };
    let test_rms_rad = test_frames.residual_rms_rad(&network)?;
    network.save(&args.out)?;
    write_loss_curve(&args.out, &history)?;
    Ok(Trained {
        network,
        history,
        test_rms_rad,
    })
}

/// `W.loss.csv` and `W.loss.png` beside the weights `W.npz`.
fn write_loss_curve(weights: &Path, history: &[EpochRecord]) -> Result<(), CliError> {
    let mut csv = String::from("epoch,learning_rate,train_rms_rad,test_rms_rad\n");
    for r in history {
        csv += &format!(
            "{},{:.6e},{:.6e},{:.6e}\n",
            r.epoch, r.learning_rate, r.train_rms_rad, r.test_rms_rad
        );
    }
    let csv_path = weights.with_extension("loss.csv");
    std::fs::write(&csv_path, csv).map_err(|e| CliError::io(&csv_path, e))?;
    let series = |name: &str, value: fn(&EpochRecord) -> f64| Series {
        name: name.into(),
        points: history.iter().map(|r| (r.epoch as f64, value(r))).collect(),
    };
    line_plot(
        &weights.with_extension("loss.png"),
        &LineAxes {
            title: "Neural network training (residual wavefront RMS)",
            x_label: "epoch",
            y_label: "residual RMS (rad)",
            log_y: true,
        },
        &[series("train", |r| r.train_rms_rad), series("test", |r| r.test_rms_rad)],
    )
}

/// [`load_network`] when a path is given (the optional `--net` of recon and analyze).
pub fn load_optional_network(
    path: Option<&Path>,
    model: &LanternModel,
) -> Result<Option<NeuralReconstructor>, CliError> {
    path.map(|path| load_network(path, model)).transpose()
}

/// Loads a network and checks it reads the model's ports and returns its modes.
pub fn load_network(path: &Path, model: &LanternModel) -> Result<NeuralReconstructor, CliError> {
    let network = NeuralReconstructor::load(path)?;
    if (network.n_ports(), network.n_modes()) != (model.n_ports(), model.n_modes()) {
        return Err(CliError::Usage(format!(
            "{}: the network maps {} ports to {} modes but the model has {} ports and {} modes",
            path.display(),
            network.n_ports(),
            network.n_modes(),
            model.n_ports(),
            model.n_modes()
        )));
    }
    Ok(network)
}

pub fn run(command: &NnCommand) -> Result<(), CliError> {
    match command {
        NnCommand::Train(args) => {
            let model = load_model(&args.model)?;
            let trained = train(&model, args)?;
            println!(
                "wrote {} (hidden {:?}); residual RMS on {} test frames: {:.4e} rad",
                args.out.display(),
                trained.network.hidden_sizes(),
                args.test_samples,
                trained.test_rms_rad
            );
            Ok(())
        }
    }
}
