//! Stage 2: the paper's lantern by beam propagation (`examples/paper-19port.toml` on the paper's
//! grid unless told otherwise): its basis, power budget along z, and the lantern model it makes.

use lantern_model::Injection;
use lantern_model::bpm_basis::{BasisRun, save_basis};
use lantern_model::lantern_geometry::LanternGeometry;
use serde_json::json;

use super::{Context, Section, figure};
use crate::cli_error::CliError;
use crate::commands::bpm::{branch_in_doubt, report, solves_description};
use crate::commands::model::{build_from_basis_file, flat_jacobian_singular_values, save_with_card};

/// The modes the BPM lantern's model senses: Noll 2 to 10, the paper's 9.
pub(super) const SENSED_NOLLS: [usize; 9] = [2, 3, 4, 5, 6, 7, 8, 9, 10];
/// The paper's lantern, as shipped in `examples/`.
pub(super) const PAPER_GEOMETRY: &str = include_str!("../../examples/paper-19port.toml");

pub fn run(ctx: &Context) -> Result<Section, CliError> {
    let geometry = LanternGeometry::from_toml(PAPER_GEOMETRY, "examples/paper-19port.toml")?;
    let run = BasisRun {
        geometry,
        settings: ctx.bpm,
        reference_index: None,
        window_um: 128.0,
    }
    .validated()?;
    let bar = crate::progress::progress_bar("bpm", (run.steps_per_port() * run.geometry.ports()) as u64);
    let start = std::time::Instant::now();
    let ports = run.propagate_all(ctx.cache_dir.as_deref(), &|| bar.inc(1))?;
    let seconds = start.elapsed().as_secs_f64();
    bar.finish_and_clear();
    let (window, _) = run.window()?;
    let basis_path = ctx.file("bpm_basis.npz");
    save_basis(&basis_path, &window, &ports, &run.power_z_um())?;
    let summary = report(&run, &ports, seconds, &basis_path)?;
    let built = build_from_basis_file(Injection::default(), SENSED_NOLLS.len(), &basis_path)?;
    save_with_card(&built.model, &built.card, &ctx.file("bpm_lantern_model.npz"))?;
    // Each port's largest power at the entrance over the solves.
    let powers: Vec<f64> = ports
        .iter()
        .map(|p| p.power_at_entrance.iter().copied().fold(f64::NAN, f64::max))
        .collect();
    let (pmin, pmax) = powers
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &p| (a.min(p), b.max(p)));
    let pmean = powers.iter().sum::<f64>() / powers.len() as f64;
    let gram: Vec<f64> = summary["gram_eigenvalues"]
        .as_array()
        .map(|v| v.iter().filter_map(|x| x.as_f64()).collect())
        .unwrap_or_default();
    let s = flat_jacobian_singular_values(&built.model);
    // A basis that puts out more light than it takes in is refused here, where its cause is
    // named, rather than in the stages built on it.
    let throughput =
        lantern_design::figures_of_merit::check_throughput(built.model.flat_throughput()).map_err(|e| {
            CliError::Usage(format!(
                "the BPM lantern ({}): {e}; use --bpm-single-solve or a smaller --bpm-dz-um",
                ctx.file("bpm_lantern_model.npz").display()
            ))
        })?;
    let solves = solves_description(&run);
    let phase_change = ports
        .iter()
        .filter_map(|p| p.largest_phase_change_rad)
        .fold(f64::NAN, f64::max);
    let phase_text = if phase_change.is_nan() {
        "none: one solve".to_string()
    } else {
        format!("{phase_change:.3} rad")
    };
    let branch = match branch_in_doubt(&ports) {
        Some((port, change)) => format!(
            "\n\n**Warning:** port {port}'s entrance modes changed phase by {change:.2} rad between the two solves: \
             the extrapolation may have taken the wrong branch (check with half the dz)."
        ),
        None => String::new(),
    };
    let markdown = format!(
        "Each port's LP01 launched at the single-mode end with unit power and propagated to the entrance \
         (FD-BPM, staggered Crank-Nicolson factors, exactly unitary; PML): {} ports, {solves}, \
         on a {} um grid at {} um at the single-mode end, finer towards the entrance as the taper narrows, \
         {} PML cells; {seconds:.1} s wall time{}.\n\n\
         | quantity | value |\n|---|---|\n\
         | power at the entrance (min / mean / max over ports; each port's largest over the solves) | {pmin:.4} / {pmean:.4} / {pmax:.4} |\n\
         | Gram eigenvalues of the 19 entrance fields | {:.4} .. {:.4} |\n\
         | flat-wavefront throughput of the BPM lantern (f/6.5) | {throughput:.4} |\n\
         | Jacobian singular values at flat (per rad) | {:.3e} .. {:.3e} (condition number {:.2}) |\n\
         | largest phase change of an extrapolated entrance-mode coefficient between the solves | {phase_text} |{branch}\n\n\
         The scheme conserves the power exactly; what a port lacks at the entrance went into the absorbing \
         layers (docs/validation.md).\n\n\
         {figures}Files: `bpm_basis.npz` (fields, x_um, y_um, power_along_z, z_um), `bpm_basis.json`, `bpm_lantern_model.npz`.\n",
        ports.len(),
        ctx.bpm.width_um,
        ctx.bpm.dx_um,
        ctx.bpm.pml_cells,
        if ctx.cache_dir.is_some() {
            " (ports found in the cache take no time)"
        } else {
            ""
        },
        gram.first().copied().unwrap_or(f64::NAN),
        gram.last().copied().unwrap_or(f64::NAN),
        s[0],
        s[s.len() - 1],
        s[0] / s[s.len() - 1],
        figures = [
            figure(
                "entrance fields",
                "bpm_basis_intensities.png",
                "Each port's field at the entrance after beam propagation from its single-mode core: the BPM counterpart of the ideal lantern's basis (the paper's lantern is lightbeam's).",
            ),
            figure(
                "power along z",
                "bpm_basis_power_along_z.png",
                "Each port's power along the taper: the scheme is unitary, so what leaves the guide goes only into the absorbing layer.",
            ),
        ]
        .concat(),
    );
    Ok(Section {
        title: "BPM lantern".into(),
        markdown,
        summary: json!({
            "power_at_entrance": powers, "gram_eigenvalues": gram, "flat_throughput": throughput,
            "jacobian_singular_values": s, "wall_seconds": seconds, "solve_steps": run.solve_steps(), "largest_phase_change_rad": phase_change, "dz_um": ctx.bpm.dz_um,
            "richardson": ctx.bpm.richardson, "dx_um": ctx.bpm.dx_um,
        }),
    })
}
