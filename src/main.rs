//! `lantern`: photonic-lantern wavefront sensing from the shell. Each subcommand is a thin layer
//! over the library crates; errors are reported in one line that names the file and array.

mod cli_error;
mod commands;
mod machine;
mod model_card;
mod paper;
mod plot;
mod port_cache;
mod progress;

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};

use crate::cli_error::CliError;

#[derive(Parser)]
#[command(
    name = "lantern",
    version,
    about = "Photonic-lantern wavefront sensing: models, reconstruction, characterization, closed loops"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Build, evaluate and inspect lantern models (.npz).
    Model {
        #[command(subcommand)]
        command: commands::model::ModelCommand,
    },
    /// Reproduce the paper end to end on its defaults and write DIR/report.md with its figures.
    Paper {
        /// Output folder (created if missing).
        #[arg(long)]
        out: PathBuf,
        /// Seed of every random draw (the ideal lantern's unitary, ...).
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Transverse step of the beam propagation (the paper's: 1 um).
        #[arg(long, default_value_t = 1.0)]
        bpm_dx_um: f64,
        /// Axial step of the beam propagation, extrapolated with a solve at half of it (converged in
        /// the port intensities; the paper's run: --bpm-dz-um 50 --bpm-single-solve).
        #[arg(long, default_value_t = lantern_model::bpm::BpmSettings::default().dz_um)]
        bpm_dz_um: f64,
        /// One solve at --bpm-dz-um, not extrapolated.
        #[arg(long)]
        bpm_single_solve: bool,
        #[command(flatten)]
        cache: port_cache::PortCacheArgs,
        /// Test frames of the reconstruction study (the paper's test set has 12,000).
        #[arg(long, default_value_t = 2_000)]
        recon_samples: usize,
        /// Training epochs of the neural network (48,000 frames each).
        #[arg(long, default_value_t = lantern_calib::TrainingSettings::default().epochs)]
        nn_epochs: usize,
        /// Training frames of the neural network (the paper's 48,000; a quarter as many test frames).
        #[arg(long, default_value_t = 48_000)]
        nn_samples: usize,
        /// Ports of the random problems in the characterization study.
        #[arg(long, default_value_t = 19)]
        calib_study_ports: usize,
        /// Frames of each closed-loop run (the paper's 1000 at 800 Hz).
        #[arg(long, default_value_t = 1000)]
        loop_frames: usize,
        /// D/r0 values of the closed loop, at 500 nm (the reference of the paper's code; the scenario's `r0_wavelength_m`).
        #[arg(long, value_delimiter = ',', default_value = "8,16,32,64")]
        loop_dr0: Vec<f64>,
        /// Iterations of the design stage's short search (default: 6).
        #[arg(long)]
        design_iterations: Option<u64>,
        /// The design search's fast model: `coarse` (BPM at 2 um, the study's default) or `ideal`.
        #[arg(long, value_parser = commands::design::parse_fast_fidelity)]
        design_fast: Option<lantern_design::Fidelity>,
        /// Iterations of the short search's refinement on the study's refinement level (default: 0, none).
        #[arg(long)]
        design_refine_iterations: Option<u64>,
    },
    /// Modal coefficients from port intensities (linear, neural network, Gerchberg-Saxton or
    /// gradient phase retrieval).
    Recon(commands::recon::ReconArgs),
    /// Reconstructor studies: residual vs input RMS on random mixtures, linearity sweeps.
    Analyze {
        #[command(subcommand)]
        command: commands::analyze::AnalyzeCommand,
    },
    /// The neural-network reconstructor: train it on a lantern model.
    Nn {
        #[command(subcommand)]
        command: commands::nn::NnCommand,
    },
    /// Characterization: fit a lantern's propagation matrix from intensity-only probes.
    Calib {
        #[command(subcommand)]
        command: commands::calib::CalibCommand,
    },
    /// Port photometry on camera frames of the lantern's output face.
    Ports {
        #[command(subcommand)]
        command: commands::ports::PortsCommand,
    },
    /// The closed loop: a pyramid WFS and the lantern on one DM, every reconstructor, several D/r0.
    Loop(commands::closed_loop::LoopArgs),
    /// Lantern design: search the geometry and injection for the best wavefront sensing.
    Design {
        #[command(subcommand)]
        command: commands::design::DesignCommand,
    },
    /// A lantern's input basis by beam propagation (each port's LP01 back to the entrance).
    Bpm(commands::bpm::BpmArgs),
    /// Time the hot paths on one core, each against a baseline measured in the same run.
    Bench(commands::bench::BenchArgs),
}

fn run(cli: Cli) -> Result<(), CliError> {
    match cli.command {
        Command::Model { command } => commands::model::run(command),
        Command::Paper {
            out,
            seed,
            bpm_dx_um,
            bpm_dz_um,
            bpm_single_solve,
            cache,
            recon_samples,
            nn_epochs,
            nn_samples,
            calib_study_ports,
            loop_frames,
            loop_dr0,
            design_iterations,
            design_fast,
            design_refine_iterations,
        } => {
            let bpm = lantern_model::bpm::BpmSettings {
                dx_um: bpm_dx_um,
                dz_um: bpm_dz_um,
                richardson: !bpm_single_solve,
                ..Default::default()
            };
            paper::run(paper::Context {
                out,
                seed,
                bpm,
                cache_dir: cache.dir(),
                recon_samples,
                nn_epochs,
                nn_samples,
                calib_study_ports,
                loop_frames,
                loop_dr0,
                design_iterations,
                design_fast,
                design_refine_iterations,
            })
        }
        Command::Bpm(args) => commands::bpm::run(&args),
        Command::Loop(args) => commands::closed_loop::run(&args),
        Command::Design { command } => commands::design::run(&command),
        Command::Calib { command } => commands::calib::run(command),
        Command::Ports { command } => commands::ports::run(command),
        Command::Recon(args) => commands::recon::run(&args),
        Command::Analyze { command } => commands::analyze::run(&command),
        Command::Nn { command } => commands::nn::run(&command),
        Command::Bench(args) => commands::bench::run(&args),
    }
}

/// Restores the default action of SIGPIPE, which Rust's runtime ignores: `lantern ... | head`
/// then ends quietly when the reader closes the pipe, as any Unix tool does, instead of `println!`
/// panicking on the write error.
#[cfg(unix)]
fn restore_default_sigpipe() {
    const SIGPIPE: i32 = 13; // Linux and the BSDs, macOS included
    const SIG_DFL: usize = 0;
    unsafe extern "C" {
        fn signal(signum: i32, handler: usize) -> usize;
    }
    // SAFETY: `signal` is the C library's; setting the default disposition of SIGPIPE before any
    // thread is started installs no handler and touches no Rust state.
    unsafe {
        signal(SIGPIPE, SIG_DFL);
    }
}

fn main() -> ExitCode {
    #[cfg(unix)]
    restore_default_sigpipe();
    // faer's solvers called without an explicit parallelism (the small Cholesky solves of the
    // gradient reconstructor, inside the loop's parallel runs) block their work by the number of
    // threads, which changes the rounding: run them sequentially, so that a seed gives the same
    // numbers on any number of threads. The one-off SVDs and QRs of calibration and
    // characterization run sequentially too (on 2 cores the pyramid calibration took as long);
    // the pseudo-inverse's large product names its parallelism.
    faer::set_global_parallelism(faer::Par::Seq);
    let cli = Cli::parse();
    if let Err(e) = lantern_model::simd::SimdLevel::requested() {
        eprintln!("error: {e}");
        return ExitCode::FAILURE;
    }
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}
