//! `lantern bpm`: a lantern's input basis by beam propagation, with its power budget and figures.

use std::path::PathBuf;
use std::time::Instant;

use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use lantern_model::bpm::BpmSettings;
use lantern_model::bpm_basis::{BasisRun, PortField, save_basis};
use lantern_model::bpm_extrapolation::BRANCH_IN_DOUBT_RAD;
use lantern_model::input_basis::InputBasis;
use lantern_model::lantern_geometry::LanternGeometry;
use serde_json::json;

use crate::cli_error::CliError;
use crate::plot::{Image, LineAxes, Series, image_grid, line_plot};
use crate::port_cache::PortCacheArgs;

#[derive(Args)]
pub struct BpmArgs {
    /// Lantern geometry (TOML), e.g. examples/paper-19port.toml.
    #[arg(long)]
    pub geometry: PathBuf,
    /// Output basis file (.npz); figures and a JSON summary are written beside it.
    #[arg(long)]
    pub out: PathBuf,
    /// Axial step (away from the ends, where the steps shrink to an eighth of it). By default the
    /// basis is Richardson's extrapolation of two solves, at this step and at half of it
    /// (converged in the port intensities; docs/validation.md).
    #[arg(long, default_value_t = BpmSettings::default().dz_um)]
    pub dz_um: f64,
    /// One solve at --dz-um, not extrapolated (the paper's run: --dz-um 50 --single-solve).
    #[arg(long)]
    pub single_solve: bool,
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
    #[command(flatten)]
    pub cache: PortCacheArgs,
}

/// Runs the basis and returns the ports' results with the run.
pub fn compute(args: &BpmArgs) -> Result<(BasisRun, Vec<PortField>, f64), CliError> {
    let geometry = LanternGeometry::load(&args.geometry)?;
    let settings = BpmSettings {
        dx_um: args.dx_um,
        dz_um: args.dz_um,
        width_um: args.width_um,
        pml_cells: args.pml_cells,
        richardson: !args.single_solve,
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
    let cache = args.cache.dir();
    let bar = ProgressBar::new((run.steps_per_port() * ports.len()) as u64);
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
    save_basis(&args.out, &window, &results, &run.power_z_um())?;
    let summary = report(&run, &results, seconds, &args.out)?;
    let solves = solves_description(&run);
    if let Some((port, change)) = branch_in_doubt(&results) {
        eprintln!(
            "warning: port {port}'s entrance modes changed phase by up to {change:.2} rad between the two solves \
             (beyond {BRANCH_IN_DOUBT_RAD:.2}): the extrapolation may have taken the wrong branch; halve --dz-um to check"
        );
    }
    println!(
        "wrote {} ({} ports, {solves}, {:.1} s); largest power at the entrance {:.6} (per solve), in the window {:.6}",
        args.out.display(),
        results.len(),
        seconds,
        summary["largest_power_at_entrance"],
        summary["largest_power_in_window"]
    );
    Ok(())
}

/// The solves of a run in words: "N steps of dz um" (with the shorter end steps), and Richardson's
/// extrapolation from the second when there are two.
pub fn solves_description(run: &BasisRun) -> String {
    let dz = run.settings.dz_um;
    let steps = run.solve_steps();
    match steps[..] {
        [one] => format!("{one} steps of {dz} um"),
        [coarse, fine] => format!(
            "Richardson's extrapolation of {coarse} steps of {dz} um and {fine} of {} um",
            0.5 * dz
        ),
        _ => unreachable!("one or two solves"),
    }
}

/// The port whose extrapolated entrance-mode coefficients changed phase the most between the two
/// solves, with that change, when it is beyond the principal branch's margin (the extrapolation
/// may then be wrong; a smaller dz settles it).
pub fn branch_in_doubt(results: &[PortField]) -> Option<(usize, f64)> {
    results
        .iter()
        .filter_map(|r| r.largest_phase_change_rad.map(|a| (r.port, a)))
        .filter(|&(_, a)| a > BRANCH_IN_DOUBT_RAD)
        .max_by(|a, b| a.1.total_cmp(&b.1))
}

/// Figures and the JSON summary beside a basis file; returns the summary.
pub fn report(
    run: &BasisRun,
    results: &[PortField],
    seconds: f64,
    out: &std::path::Path,
) -> Result<serde_json::Value, CliError> {
    let (window, _) = run.window()?;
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
    let z_um = run.power_z_um();
    let series: Vec<Series> = results
        .iter()
        .map(|r| Series {
            name: format!("port {}", r.port),
            points: z_um.iter().copied().zip(r.power_along_z.iter().copied()).collect(),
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
    let at_entrance: Vec<Vec<f64>> = results.iter().map(|r| r.power_at_entrance.clone()).collect();
    let largest = |v: &mut dyn Iterator<Item = f64>| v.fold(0.0, f64::max);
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
        "dz_um": run.settings.dz_um, "grid": run.settings, "reference_index": run.n0(),
        "solve_steps": run.solve_steps(),
        "power_at_entrance": at_entrance,
        "largest_power_at_entrance": largest(&mut at_entrance.iter().flatten().copied()),
        "power_in_window": in_window,
        "largest_power_in_window": largest(&mut in_window.iter().copied()),
        "gram_eigenvalues": gram,
        "largest_phase_change_rad": results.iter().map(|r| r.largest_phase_change_rad).collect::<Vec<_>>(),
        "extrapolation_branch_in_doubt": branch_in_doubt(results).map(|(p, a)| json!({"port": p, "phase_change_rad": a})),
        "wall_seconds": seconds,
        "step_ms_per_core": seconds * 1e3 * rayon::current_num_threads().min(results.len()) as f64 / (run.steps_per_port() * results.len()) as f64,
        "cache_key": run.cache_key(),
        "figures": [basis_png, power_png],
    });
    let path = out.with_extension("json");
    std::fs::write(&path, serde_json::to_string_pretty(&summary).expect("serialises"))
        .map_err(|e| CliError::io(&path, e))?;
    Ok(summary)
}
