//! `lantern bpm`: a lantern's input basis by beam propagation, with its power budget and figures.

use std::path::PathBuf;
use std::time::Instant;

use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use lantern_model::bpm::BpmSettings;
use lantern_model::bpm_basis::{BasisRun, PortField, default_cache_dir, save_basis};
use lantern_model::input_basis::InputBasis;
use lantern_model::lantern_geometry::LanternGeometry;
use serde_json::json;

use crate::cli_error::CliError;
use crate::plot::{Image, LineAxes, Series, image_grid, line_plot};

#[derive(Args)]
pub struct BpmArgs {
    /// Lantern geometry (TOML), e.g. examples/paper-19port.toml.
    #[arg(long)]
    pub geometry: PathBuf,
    /// Output basis file (.npz); figures and a JSON summary are written beside it.
    #[arg(long)]
    pub out: PathBuf,
    #[arg(long, default_value_t = 50.0)]
    pub dz_um: f64,
    #[arg(long, default_value_t = 1.0)]
    pub dx_um: f64,
    #[arg(long, default_value_t = 512.0)]
    pub width_um: f64,
    /// Absorbing cells on each side.
    #[arg(long, default_value_t = 8)]
    pub pml_cells: usize,
    /// Reference index (default: the cladding index).
    #[arg(long)]
    pub n0: Option<f64>,
    /// Side of the window around the axis kept in the basis file.
    #[arg(long, default_value_t = 128.0)]
    pub window_um: f64,
    /// Propagate one port only.
    #[arg(long)]
    pub port: Option<usize>,
    /// Cache folder (default: $LANTERN_CACHE_DIR, else ~/.cache/lantern).
    #[arg(long)]
    pub cache_dir: Option<PathBuf>,
    /// Recompute even what the cache holds, and store nothing.
    #[arg(long)]
    pub no_cache: bool,
}

/// Runs the basis and returns the ports' results with the run.
pub fn compute(args: &BpmArgs) -> Result<(BasisRun, Vec<PortField>, f64), CliError> {
    let geometry = LanternGeometry::load(&args.geometry)?;
    let settings = BpmSettings {
        dx_um: args.dx_um,
        dz_um: args.dz_um,
        width_um: args.width_um,
        pml_cells: args.pml_cells,
        ..BpmSettings::default()
    };
    let run = BasisRun {
        geometry,
        settings,
        reference_index: args.n0,
        window_um: args.window_um,
    }
    .validated()
    .map_err(|e| CliError::Usage(format!("{}: {e}", args.geometry.display())))?;
    let ports: Vec<usize> = match args.port {
        Some(p) if p >= run.geometry.ports() => {
            return Err(CliError::Usage(format!(
                "--port {p}: the lantern has ports 0..{}",
                run.geometry.ports() - 1
            )));
        }
        Some(p) => vec![p],
        None => (0..run.geometry.ports()).collect(),
    };
    let cache = if args.no_cache {
        None
    } else {
        args.cache_dir.clone().or_else(default_cache_dir)
    };
    let (steps, _) = run.steps();
    let bar = ProgressBar::new((steps * ports.len()) as u64);
    bar.set_style(
        ProgressStyle::with_template("bpm {bar:30} {pos}/{len} steps ({elapsed}, eta {eta})")
            .expect("a valid template"),
    );
    let start = Instant::now();
    let on_step = || bar.inc(1);
    let results = if ports.len() == 1 {
        vec![run.port_cached(ports[0], cache.as_deref(), &on_step)?]
    } else {
        run.propagate_all(cache.as_deref(), &on_step)?
    };
    bar.finish_and_clear();
    Ok((run, results, start.elapsed().as_secs_f64()))
}

pub fn run(args: &BpmArgs) -> Result<(), CliError> {
    let (run, results, seconds) = compute(args)?;
    let (window, _) = run.window()?;
    let (steps, dz) = run.steps();
    save_basis(&args.out, &window, &results, dz)?;
    let summary = report(&run, &results, seconds, &args.out)?;
    println!(
        "wrote {} ({} ports, {} steps of {dz} um, {:.1} s); power at the entrance {}",
        args.out.display(),
        results.len(),
        steps,
        seconds,
        summary["power_at_entrance"]
    );
    Ok(())
}

/// Figures and the JSON summary beside a basis file; returns the summary.
pub fn report(
    run: &BasisRun,
    results: &[PortField],
    seconds: f64,
    out: &std::path::Path,
) -> Result<serde_json::Value, CliError> {
    let (window, _) = run.window()?;
    let (steps, dz) = run.steps();
    let stem = out.with_extension("");
    let half = 0.5 * window.nx as f64 * window.delta;
    let radius = run.geometry.cladding_radius_um;
    let intensities: Vec<Vec<f64>> = results
        .iter()
        .map(|r| r.field.iter().map(|z| z.norm_sqr()).collect())
        .collect();
    let images: Vec<Image> = results
        .iter()
        .zip(&intensities)
        .map(|(r, data)| Image {
            data,
            nx: window.nx,
            ny: window.ny,
            extent: (
                window.x0 - 0.5 * window.delta,
                window.x0 - 0.5 * window.delta + 2.0 * half,
                window.y0 - 0.5 * window.delta,
                window.y0 - 0.5 * window.delta + 2.0 * half,
            ),
            title: format!("port {}", r.port),
            log_decades: None,
            circles: vec![(0.0, 0.0, radius)],
        })
        .collect();
    let basis_png = PathBuf::from(format!("{}_intensities.png", stem.display()));
    image_grid(&basis_png, "Entrance fields of the ports (|field|^2)", &images, 5)?;
    let series: Vec<Series> = results
        .iter()
        .map(|r| Series {
            name: format!("port {}", r.port),
            points: r
                .power_along_z
                .iter()
                .enumerate()
                .map(|(j, &p)| (run.geometry.length_um - j as f64 * dz, p))
                .collect(),
        })
        .collect();
    let power_png = PathBuf::from(format!("{}_power_along_z.png", stem.display()));
    line_plot(
        &power_png,
        &LineAxes {
            title: "Power along the lantern (from the single-mode end)",
            x_label: "z from the entrance (um)",
            y_label: "power / launched",
            log_y: false,
        },
        &series,
    )?;
    let at_entrance: Vec<f64> = results
        .iter()
        .map(|r| *r.power_along_z.last().unwrap_or(&f64::NAN))
        .collect();
    let in_window: Vec<f64> = intensities
        .iter()
        .map(|i| i.iter().sum::<f64>() * window.weight())
        .collect();
    let gram = if results.len() == run.geometry.ports() {
        let fields = results.iter().flat_map(|r| r.field.iter().copied()).collect();
        let labels = results.iter().map(|r| format!("port {}", r.port)).collect();
        Some(InputBasis::new(window.clone(), fields, labels)?.gram_eigenvalues()?)
    } else {
        None
    };
    let summary = json!({
        "ports": results.iter().map(|r| r.port).collect::<Vec<_>>(),
        "steps": steps, "dz_um": dz, "grid": run.settings, "reference_index": run.n0(),
        "power_at_entrance": at_entrance,
        "power_in_window": in_window,
        "gram_eigenvalues": gram,
        "wall_seconds": seconds,
        "step_ms_per_core": seconds * 1e3 * rayon::current_num_threads().min(results.len()) as f64 / (steps * results.len()) as f64,
        "cache_key": run.cache_key(),
        "figures": [basis_png, power_png],
    });
    let path = out.with_extension("json");
    std::fs::write(&path, serde_json::to_string_pretty(&summary).expect("serialises"))
        .map_err(|e| CliError::io(&path, e))?;
    Ok(summary)
}
