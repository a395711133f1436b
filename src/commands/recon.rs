//! `lantern recon`: modal coefficients from port intensities with any reconstructor.

use std::path::PathBuf;

use clap::{Args, ValueEnum};
use lantern_calib::{LinearReconstructor, Regularisation};
use lantern_model::array_io::{Array, read_npy, write_npy};
use lantern_model::gerchberg_saxton::{GerchbergSaxton, GsAcceleration, GsSettings};
use lantern_model::gradient_retrieval::{GradientRetrieval, GradientSettings, Weighting};
use lantern_model::model_file::load_model;
use lantern_model::{LanternModel, Reconstructor};

use crate::cli_error::CliError;
use crate::commands::nn::load_optional_network;

#[derive(Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Method {
    /// Push-pull interaction matrix, SVD pseudo-inverse.
    Linear,
    /// The trained neural network of `lantern nn train` (needs --net).
    Nn,
    /// Levenberg-Marquardt on the exact Jacobian, warm-started from the network if --net is
    /// given, else from the linear estimate.
    Gradient,
    /// Gerchberg-Saxton on the collapsed model.
    Gs,
}

/// How Gerchberg-Saxton iterates.
#[derive(Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum GsAccelerationArg {
    /// The paper's algorithm, plain iterations.
    None,
    /// Anderson acceleration towards the same fixed point, safeguarded by the step length.
    Anderson,
}

/// Where Gerchberg-Saxton starts.
#[derive(Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum GsStartArg {
    /// The paper's: a flat wavefront.
    Flat,
    /// The linear reconstructor's estimate: the same accuracy in fewer iterations (docs/performance.md).
    Linear,
}

/// Gerchberg-Saxton's options, shared by the commands that run it.
#[derive(Args, Clone, Copy)]
pub struct GsArgs {
    /// Gerchberg-Saxton iterations, at most.
    #[arg(long, default_value_t = GsSettings::default().max_iterations)]
    pub gs_iterations: usize,
    /// Gerchberg-Saxton stops when a step changes the coefficients by less than this (rad).
    #[arg(long, default_value_t = GsSettings::default().tolerance_rad)]
    pub gs_tolerance_rad: f64,
    /// How Gerchberg-Saxton iterates (`none`: the paper's plain algorithm).
    #[arg(long, value_enum, default_value_t = GsAccelerationArg::Anderson)]
    pub gs_acceleration: GsAccelerationArg,
    /// Where Gerchberg-Saxton starts (`flat`: the paper's).
    #[arg(long, value_enum, default_value_t = GsStartArg::Linear)]
    pub gs_start: GsStartArg,
}

impl Default for GsArgs {
    fn default() -> Self {
        Self {
            gs_iterations: GsSettings::default().max_iterations,
            gs_tolerance_rad: GsSettings::default().tolerance_rad,
            gs_acceleration: GsAccelerationArg::Anderson,
            gs_start: GsStartArg::Linear,
        }
    }
}

impl GsArgs {
    /// The solver settings these options give.
    pub fn settings(&self) -> GsSettings {
        GsSettings {
            max_iterations: self.gs_iterations,
            tolerance_rad: self.gs_tolerance_rad,
            acceleration: match self.gs_acceleration {
                GsAccelerationArg::None => GsAcceleration::None,
                GsAccelerationArg::Anderson => GsSettings::default().acceleration,
            },
        }
    }

    /// The solver on `model`, started where these options say (`linear`: from `linear`).
    pub fn solver<'a>(
        &self,
        model: &'a LanternModel,
        linear: &'a LinearReconstructor,
    ) -> Result<GerchbergSaxton<'a>, CliError> {
        let start: Option<&dyn Reconstructor> = match self.gs_start {
            GsStartArg::Flat => None,
            GsStartArg::Linear => Some(linear),
        };
        Ok(GerchbergSaxton::new(model, self.settings(), start)?)
    }
}

#[derive(Args)]
pub struct ReconArgs {
    /// Lantern model (.npz).
    #[arg(long)]
    pub model: PathBuf,
    #[arg(long, value_enum)]
    pub method: Method,
    /// Network weights (.npz of `lantern nn train`): the `nn` method, and the warm start of
    /// `gradient`.
    #[arg(long)]
    pub net: Option<PathBuf>,
    /// Port intensities float64 [S, N] (or one frame [N]).
    #[arg(long)]
    pub intensities: PathBuf,
    /// Output coefficients float64 [S, M].
    #[arg(long)]
    pub out: PathBuf,
    /// Push-pull amplitude of the linear calibration (rad).
    #[arg(long, default_value_t = 0.01)]
    pub push_pull_rad: f64,
    /// Relative singular-value cutoff of the command matrix.
    #[arg(long, default_value_t = 1e-3)]
    pub svd_cutoff: f64,
    /// Extra starts of the gradient solver beyond the warm start.
    #[arg(long, default_value_t = GradientSettings::default().extra_starts)]
    pub starts: usize,
    /// Weight the misfit for photon noise (1 / intensity).
    #[arg(long)]
    pub photon_weighting: bool,
    #[command(flatten)]
    pub gs: GsArgs,
    /// Seed of the extra starts.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
}

pub fn run(args: &ReconArgs) -> Result<(), CliError> {
    let model = load_model(&args.model)?;
    let n = model.n_ports();
    let origin = args.intensities.display().to_string();
    let frames: Array<f64> = read_npy(&args.intensities, "intensities")?;
    if frames.shape.len() == 1 {
        frames.require_shape(&origin, "intensities", &[Some(n)])?;
    } else {
        frames.require_shape(&origin, "intensities", &[None, Some(n)])?;
    }
    frames.require_finite(&origin, "intensities")?;
    let linear = LinearReconstructor::calibrate(
        &model,
        args.push_pull_rad,
        Regularisation::Cutoff {
            fraction: args.svd_cutoff,
        },
    )?;
    let settings = GradientSettings {
        extra_starts: args.starts,
        seed: args.seed,
        weighting: if args.photon_weighting {
            Weighting::Photon { floor: 1e-6 }
        } else {
            Weighting::Uniform
        },
        ..GradientSettings::default()
    };
    let network = load_optional_network(args.net.as_deref(), &model)?;
    let warm_start: &dyn Reconstructor = match &network {
        Some(network) => network,
        None => &linear,
    };
    let gradient = GradientRetrieval::new(&model, settings, Some(warm_start));
    let gs = args.gs.solver(&model, &linear)?;
    let reconstructor: &dyn Reconstructor = match args.method {
        Method::Linear => &linear,
        Method::Nn => network
            .as_ref()
            .ok_or_else(|| CliError::Usage("--method nn needs --net WEIGHTS.npz (from `lantern nn train`)".into()))?,
        Method::Gradient => &gradient,
        Method::Gs => &gs,
    };
    let coefficients = reconstructor.reconstruct_batch(&frames.data)?;
    let s = frames.data.len() / n;
    write_npy(&args.out, &[s, model.n_modes()], &coefficients)?;
    println!(
        "wrote {} ({s} x {} coefficients, {})",
        args.out.display(),
        model.n_modes(),
        reconstructor.name()
    );
    Ok(())
}
