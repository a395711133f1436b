//! `lantern paper --out DIR`: the paper reproduced end to end on its defaults. Each stage writes
//! its files into DIR and returns a report section; the report (`report.md`, and `report.html` with
//! its figures embedded) and a JSON summary close the run.

mod bpm_stage;
mod characterization_stage;
mod design_stage;
mod lantern_stage;
mod loop_stage;
mod reconstruction_stage;
mod report_html;
mod run_record;

use std::path::PathBuf;
use std::time::Instant;

use lantern_model::bpm::BpmSettings;

use crate::cli_error::CliError;
use run_record::RunRecord;

/// What every stage sees.
pub struct Context {
    pub out: PathBuf,
    pub seed: u64,
    /// Grid of the beam propagation.
    pub bpm: BpmSettings,
    /// Where beam-propagated ports are cached (none: always recompute).
    pub cache_dir: Option<PathBuf>,
    /// Test frames of the reconstruction study.
    pub recon_samples: usize,
    /// Training epochs of the neural network.
    pub nn_epochs: usize,
    /// Training frames of the neural network (a quarter as many test frames).
    pub nn_samples: usize,
    /// Ports of the random problems in the characterization study.
    pub calib_study_ports: usize,
    /// Frames of each closed-loop run.
    pub loop_frames: usize,
    /// D/r0 values of the closed loop.
    pub loop_dr0: Vec<f64>,
    /// Iterations of the design stage's short search (6 when not given).
    pub design_iterations: Option<u64>,
    /// The short search's fast model (the shipped study's when not given).
    pub design_fast: Option<lantern_design::Fidelity>,
    /// Iterations of the short search's refinement (none when not given).
    pub design_refine_iterations: Option<u64>,
}

impl Context {
    /// A path inside the output folder.
    pub fn file(&self, name: &str) -> PathBuf {
        self.out.join(name)
    }
}

/// A figure of the report with its caption: one sentence of what it shows and how it compares
/// with the paper.
pub fn figure(alt: &str, path: &str, caption: &str) -> String {
    format!("![{alt}]({path})\n\n*{caption}*\n\n")
}

/// A stage's contribution to the report.
pub struct Section {
    pub title: String,
    pub markdown: String,
    /// Key figures for `summary.json`.
    pub summary: serde_json::Value,
}

type Stage = fn(&Context) -> Result<Section, CliError>;

/// The stages, in the paper's order; later capabilities add theirs here.
const STAGES: &[(&str, Stage)] = &[
    ("lantern model", lantern_stage::run),
    ("BPM lantern", bpm_stage::run),
    ("reconstruction", reconstruction_stage::run),
    ("characterization", characterization_stage::run),
    ("closed loop", loop_stage::run),
    ("lantern design", design_stage::run),
];

pub fn run(ctx: Context) -> Result<(), CliError> {
    let (out, seed) = (ctx.out.as_path(), ctx.seed);
    std::fs::create_dir_all(out).map_err(|e| CliError::io(out, e))?;
    let start = Instant::now();
    let mut sections = Vec::new();
    let mut stages = Vec::new();
    for (i, (name, stage)) in STAGES.iter().enumerate() {
        eprintln!("stage {}/{}: {name}", i + 1, STAGES.len());
        let begun = Instant::now();
        sections.push(stage(&ctx)?);
        let wall_s = begun.elapsed().as_secs_f64();
        eprintln!("stage {}/{}: {name} done in {wall_s:.1} s", i + 1, STAGES.len());
        stages.push((*name, wall_s));
    }
    let run = RunRecord::new(&ctx, stages, start.elapsed().as_secs_f64());
    let mut report = format!(
        "# lantern: the paper reproduced\n\nSengupta et al. 2024, *Photonic lantern wavefront reconstruction in a multi-wavefront \
         sensor single-conjugate adaptive optics system*, on its defaults.\nMade by `lantern paper --out {} --seed {seed}`.\n\n{}",
        out.display(),
        run.markdown()
    );
    let mut summary = serde_json::Map::new();
    summary.insert("run".into(), run.json());
    for s in &sections {
        report += &format!("\n## {}\n\n{}\n", s.title, s.markdown);
        summary.insert(s.title.clone(), s.summary.clone());
    }
    let report_path = ctx.file("report.md");
    std::fs::write(&report_path, &report).map_err(|e| CliError::io(&report_path, e))?;
    report_html::write(&ctx.out, &report, &ctx.file("report.html"))?;
    let summary_path = ctx.file("summary.json");
    let text = serde_json::to_string_pretty(&serde_json::Value::Object(summary)).expect("the summary serialises");
    std::fs::write(&summary_path, text).map_err(|e| CliError::io(&summary_path, e))?;
    println!("wrote {} ({:.0} s)", report_path.display(), run.total_wall_s);
    Ok(())
}
