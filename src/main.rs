//! `lantern`: photonic-lantern wavefront sensing from the shell. Each subcommand is a thin layer
//! over the library crates; errors are reported in one line that names the file and array.

mod cli_error;
mod commands;
mod model_card;
mod paper;
mod plot;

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
    },
    /// A lantern's input basis by beam propagation (each port's LP01 back to the entrance).
    Bpm(commands::bpm::BpmArgs),
    /// Time the hot paths on one core, each against a baseline measured in the same run.
    Bench(commands::bench::BenchArgs),
}

fn run(cli: Cli) -> Result<(), CliError> {
    match cli.command {
        Command::Model { command } => commands::model::run(command),
        Command::Paper { out, seed } => paper::run(&out, seed),
        Command::Bpm(args) => commands::bpm::run(&args),
        Command::Bench(args) => commands::bench::run(&args),
    }
}

fn main() -> ExitCode {
    match run(Cli::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}
