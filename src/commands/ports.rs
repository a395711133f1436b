//! `lantern ports extract`: port intensities float64 [Q, N] from camera frames of the lantern's
//! output face (`.npy` float64 [Q, H, W] or a FITS cube; a single image [H, W] is one frame), by
//! aperture photometry.

use std::path::{Path, PathBuf};

use clap::Subcommand;
use lantern_calib::fits::read_fits;
use lantern_calib::photometry::{Apertures, Frames, PortPosition, extract, find_ports};
use lantern_model::array_io::{Array, read_npy, write_npy};

use crate::cli_error::CliError;

#[derive(Subcommand)]
pub enum PortsCommand {
    /// Aperture photometry of every port in every frame.
    Extract {
        /// Frames: .npy float64 [Q, H, W], or a FITS primary HDU (.fits, .fit, .fts) [Q, H, W]; a
        /// single image [H, W] is one frame.
        #[arg(long)]
        frames: PathBuf,
        /// Output intensities float64 [Q, N]; the port positions go to <stem>_ports.json.
        #[arg(long)]
        out: PathBuf,
        /// Number of ports to find on the mean frame.
        #[arg(long, default_value_t = 19)]
        ports: usize,
        /// Port positions instead of finding them: JSON [{"x": .., "y": ..}, ...] in pixels.
        #[arg(long)]
        positions: Option<PathBuf>,
        /// Aperture radius (pixels).
        #[arg(long, default_value_t = 3.0)]
        aperture_px: f64,
        /// Background annulus inner radius (pixels).
        #[arg(long, default_value_t = 5.0)]
        annulus_inner_px: f64,
        /// Background annulus outer radius (pixels).
        #[arg(long, default_value_t = 8.0)]
        annulus_outer_px: f64,
    },
}

fn read_frames(path: &Path) -> Result<Frames, CliError> {
    let origin = path.display().to_string();
    let is_fits = path
        .extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| ["fits", "fit", "fts"].contains(&e.to_ascii_lowercase().as_str()));
    let (mut shape, data) = if is_fits {
        let image = read_fits(path)?;
        (image.shape, image.data)
    } else {
        let frames: Array<f64> = read_npy(path, "frames")?;
        (frames.shape, frames.data)
    };
    if shape.len() == 2 {
        shape.insert(0, 1);
    }
    Ok(Frames::new(&origin, &shape, data)?)
}

pub fn run(command: PortsCommand) -> Result<(), CliError> {
    let PortsCommand::Extract {
        frames,
        out,
        ports,
        positions,
        aperture_px,
        annulus_inner_px,
        annulus_outer_px,
    } = command;
    let apertures = Apertures {
        aperture_px,
        annulus_inner_px,
        annulus_outer_px,
    }
    .validated()?;
    let origin = frames.display().to_string();
    let frames = read_frames(&frames)?;
    let centres: Vec<PortPosition> = match &positions {
        Some(path) => {
            let text = std::fs::read_to_string(path).map_err(|e| CliError::io(path, e))?;
            serde_json::from_str(&text).map_err(|e| {
                CliError::Usage(format!(
                    "{}: port positions: {e} (expected [{{\"x\": .., \"y\": ..}}, ...])",
                    path.display()
                ))
            })?
        }
        None => find_ports(&origin, &frames, ports, apertures)?,
    };
    let y = extract(&origin, &frames, &centres, apertures)?;
    write_npy(&out, &[frames.count, centres.len()], &y)?;
    if positions.is_none() {
        let stem = out.file_stem().and_then(|s| s.to_str()).unwrap_or("ports");
        let path = out.with_file_name(format!("{stem}_ports.json"));
        let text = serde_json::to_string_pretty(&centres).expect("positions serialise");
        std::fs::write(&path, text).map_err(|e| CliError::io(&path, e))?;
    }
    println!(
        "{} ports in {} frames of {} x {}",
        centres.len(),
        frames.count,
        frames.height,
        frames.width
    );
    Ok(())
}
