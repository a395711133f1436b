//! `lantern paper --out DIR`: the paper reproduced end to end on its defaults. Each stage writes
//! its files into DIR and returns a report section; the report and a JSON summary close the run.

mod lantern_stage;

use std::path::{Path, PathBuf};

use indicatif::{ProgressBar, ProgressStyle};

use crate::cli_error::CliError;

/// What every stage sees.
pub struct Context {
    pub out: PathBuf,
    pub seed: u64,
}

impl Context {
    /// A path inside the output folder.
    pub fn file(&self, name: &str) -> PathBuf {
        self.out.join(name)
    }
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
const STAGES: &[(&str, Stage)] = &[("lantern model", lantern_stage::run)];

pub fn run(out: &Path, seed: u64) -> Result<(), CliError> {
    std::fs::create_dir_all(out).map_err(|e| CliError::io(out, e))?;
    let ctx = Context {
        out: out.to_path_buf(),
        seed,
    };
    let bar = ProgressBar::new(STAGES.len() as u64);
    bar.set_style(ProgressStyle::with_template("{bar:30} {pos}/{len} {msg} ({elapsed})").expect("a valid template"));
    let mut sections = Vec::new();
    for (name, stage) in STAGES {
        bar.set_message(*name);
        sections.push(stage(&ctx)?);
        bar.inc(1);
    }
    bar.finish_and_clear();
    let mut report = format!(
        "# lantern: the paper reproduced\n\nSengupta et al. 2024, *Photonic lantern wavefront reconstruction in a multi-wavefront \
         sensor single-conjugate adaptive optics system*, on its defaults.\nMade by `lantern paper --out {} --seed {seed}`.\n",
        out.display()
    );
    let mut summary = serde_json::Map::new();
    for s in &sections {
        report += &format!("\n## {}\n\n{}\n", s.title, s.markdown);
        summary.insert(s.title.clone(), s.summary.clone());
    }
    let report_path = ctx.file("report.md");
    std::fs::write(&report_path, report).map_err(|e| CliError::io(&report_path, e))?;
    let summary_path = ctx.file("summary.json");
    let text = serde_json::to_string_pretty(&serde_json::Value::Object(summary)).expect("the summary serialises");
    std::fs::write(&summary_path, text).map_err(|e| CliError::io(&summary_path, e))?;
    println!("wrote {}", report_path.display());
    Ok(())
}
