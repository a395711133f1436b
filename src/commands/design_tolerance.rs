//! `lantern design tolerance`: how a design's Cramer-Rao gain over the paper's lantern holds when
//! the lantern is built with errors (taper length, core radius, outer-ring rotation, f-number;
//! each alone and seeded joint draws, the config's `[tolerance]` box). Writes tolerance.csv (a row
//! as each case finishes), tolerance.json and tolerance.png.

use std::io::Write;
use std::path::{Path, PathBuf};

use clap::Args;
use lantern_design::tolerance::CaseResult;
use lantern_design::{
    DesignConfig, DesignStudy, Fidelity, FiguresOfMerit, LanternDesign, ToleranceReport, tolerance_study,
};

use super::design::{named_fidelity, write_text};
use crate::cli_error::CliError;
use crate::plot::bar_plot;
use crate::port_cache::PortCacheArgs;
use crate::progress::progress_bar;

#[derive(Args)]
pub struct ToleranceArgs {
    /// The design (a best_design.toml or examples/design-19port-best.toml: rings, f-number and
    /// sensed modes).
    #[arg(long)]
    pub design: PathBuf,
    /// Design study (TOML) whose reference design, merit, fidelity levels and `[tolerance]` box
    /// to use, e.g. examples/design-19port.toml.
    #[arg(long)]
    pub config: PathBuf,
    /// `full` (the config's verification level), `fast` or `ideal`.
    #[arg(long, default_value = "full")]
    pub fidelity: String,
    #[arg(long)]
    pub out: PathBuf,
    #[command(flatten)]
    pub cache: PortCacheArgs,
}

pub fn tolerance(args: &ToleranceArgs) -> Result<(), CliError> {
    let config = DesignConfig::load(&args.config)?;
    let origin = args.config.display().to_string();
    let text = std::fs::read_to_string(&args.design).map_err(|e| CliError::io(&args.design, e))?;
    let design_origin = args.design.display().to_string();
    if !LanternDesign::is_design_toml(&text) {
        return Err(CliError::Usage(format!(
            "{design_origin}: expected a design (rings, f_number, sensed_nolls), e.g. a best_design.toml"
        )));
    }
    let design = LanternDesign::from_toml(&text, &design_origin)?;
    let fidelity = named_fidelity(&config, &args.fidelity)?;
    let study = DesignStudy::from_config(&config, &origin)?;
    std::fs::create_dir_all(&args.out).map_err(|e| CliError::io(&args.out, e))?;
    let cache = args.cache.dir();
    let reference = study.figures(&config.design, &fidelity, cache.as_deref(), &|| {})?;
    let report = run(&study, reference, &design, &fidelity, cache.as_deref(), &args.out)?;
    let g = report.gain;
    println!(
        "wrote {} ({} cases on the {}): CRB gain over the reference {:.3}x nominal, {:.3}x to {:.3}x \
         (median {:.3}x), lowest throughput {:.4} against {:.4}{}{}",
        args.out.join("tolerance.json").display(),
        report.cases.len(),
        report.fidelity,
        g.nominal,
        g.min,
        g.max,
        g.median,
        report.min_throughput,
        report.reference.throughput,
        if g.failed > 0 {
            format!("; {} cases failed", g.failed)
        } else {
            String::new()
        },
        if g.fragile {
            format!("; FRAGILE: below {}x in the box", report.tolerances.min_gain)
        } else {
            String::new()
        },
    );
    Ok(())
}

/// The tolerance study of `design` against the `reference` design's figures (scored nominally at
/// the same level), its files written into `out`. Also `lantern design optimize --tolerance`'s
/// last step.
pub fn run(
    study: &DesignStudy,
    reference: FiguresOfMerit,
    design: &LanternDesign,
    fidelity: &Fidelity,
    cache: Option<&Path>,
    out: &Path,
) -> Result<ToleranceReport, CliError> {
    let table_path = out.join("tolerance.csv");
    let io = |e| CliError::io(&table_path, e);
    let mut table = std::fs::File::create(&table_path).map_err(io)?;
    table
        .write_all(
            b"case,length_um,core_radius_um,outer_ring_angle_deg,f_number,crb_rad,throughput,range_rms_rad,condition_number,crb_gain,status\n",
        )
        .map_err(io)?;
    let cases = study.tolerances.cases().len();
    let bar = progress_bar("design tolerance (cases)", cases as u64);
    let mut written = Ok(());
    let report = tolerance_study(study, design, reference, fidelity, cache, &|| {}, &mut |c| {
        bar.inc(1);
        // Row by row, so that a long study shows (and keeps) what it has measured.
        if written.is_ok() {
            written = table.write_all(csv_row(c).as_bytes());
        }
    });
    bar.finish_and_clear();
    written.map_err(io)?;
    write_text(
        &out.join("tolerance.json"),
        &serde_json::to_string_pretty(&report).expect("the report serialises"),
    )?;
    plot_gains(&out.join("tolerance.png"), &report)?;
    Ok(report)
}

fn csv_row(c: &CaseResult) -> String {
    let figure = |get: fn(&FiguresOfMerit) -> f64| c.figures.as_ref().map_or(f64::NAN, get);
    format!(
        "{},{},{},{},{},{:e},{},{:e},{},{},\"{}\"\n",
        c.case.name,
        c.length_um,
        c.core_radius_um,
        c.outer_ring_angle_deg,
        c.f_number,
        figure(|f| f.crb_rad),
        figure(|f| f.throughput),
        figure(|f| f.range_rms_rad),
        figure(|f| f.condition_number),
        c.gain.unwrap_or(f64::NAN),
        c.status.replace('"', "'")
    )
}

/// The gain of every case (a failed case draws no bar), short labels: `L+` taper length, `r`
/// core radius, `a` outer-ring angle, `f` f-number, `J` joint draws.
fn plot_gains(path: &Path, report: &ToleranceReport) -> Result<(), CliError> {
    let label = |name: &str| -> String {
        let short = [
            ("nominal", "nom"),
            ("length ", "L"),
            ("core radius ", "r"),
            ("outer ring ", "a"),
            ("f-number ", "f"),
            ("joint ", "J"),
        ];
        short
            .iter()
            .find_map(|(long, s)| name.strip_prefix(long).map(|rest| format!("{s}{rest}")))
            .unwrap_or_else(|| name.to_string())
    };
    let labels: Vec<String> = report.cases.iter().map(|c| label(&c.case.name)).collect();
    let gains: Vec<f64> = report.cases.iter().map(|c| c.gain.unwrap_or(0.0)).collect();
    let title = format!(
        "CRB gain over the reference under build errors (fragile below {}x)",
        report.tolerances.min_gain
    );
    bar_plot(
        path,
        &title,
        "CRB gain",
        &labels,
        &gains,
        Some(report.tolerances.min_gain),
    )
}
