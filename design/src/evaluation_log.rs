//! Every evaluation of a search or sweep, one CSV row each, written as it completes. The file
//! is also the checkpoint: the searches are deterministic for a seed, so a resumed run replays
//! the same points and takes the logged ones from the file instead of recomputing them.
//!
//! Columns: `index`, the normalised coordinates `u_0 ..`, the free parameters by name, the
//! figures of merit, `objective`, `seconds`, `status` (`ok` or why the design failed).

use std::collections::HashMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

use crate::error::{DesignError, Result};
use crate::figures_of_merit::FiguresOfMerit;

/// One evaluated design.
#[derive(Debug, Clone, PartialEq)]
pub struct Evaluation {
    pub index: usize,
    /// Normalised coordinates in the unit box.
    pub u: Vec<f64>,
    /// Physical values of the free parameters.
    pub values: Vec<f64>,
    /// `None` when the design could not be built.
    pub figures: Option<FiguresOfMerit>,
    pub objective: f64,
    pub seconds: f64,
    pub status: String,
}

const FIGURES: [&str; 4] = ["crb_rad", "condition_number", "range_rms_rad", "throughput"];

/// The CSV header for free parameters `names`.
pub fn header(names: &[String]) -> String {
    let mut cols = vec!["index".to_string()];
    cols.extend((0..names.len()).map(|i| format!("u_{i}")));
    cols.extend(names.iter().cloned());
    cols.extend(FIGURES.iter().map(|s| s.to_string()));
    cols.extend(["objective", "seconds", "status"].map(String::from));
    cols.join(",")
}

/// One CSV row (floats in Rust's shortest round-trip form, so a resume matches exactly).
pub fn row(e: &Evaluation) -> String {
    let mut cols = vec![e.index.to_string()];
    cols.extend(e.u.iter().map(|v| v.to_string()));
    cols.extend(e.values.iter().map(|v| v.to_string()));
    match &e.figures {
        Some(f) => cols.extend([f.crb_rad, f.condition_number, f.range_rms_rad, f.throughput].map(|v| v.to_string())),
        None => cols.extend(["NaN"; 4].map(String::from)),
    }
    cols.push(e.objective.to_string());
    cols.push(format!("{:.3}", e.seconds));
    cols.push(e.status.replace([',', '\n'], ";"));
    cols.join(",")
}

/// Reads an evaluation CSV written for free parameters `names`.
pub fn read_csv(path: &Path, names: &[String]) -> Result<Vec<Evaluation>> {
    let text = std::fs::read_to_string(path).map_err(|e| DesignError::io(path, e))?;
    let origin = path.display().to_string();
    let mut lines = text.lines();
    let expected = header(names);
    if lines.next() != Some(expected.as_str()) {
        return Err(DesignError::config(
            &origin,
            format!("the header is not that of this search's free parameters: expected `{expected}`"),
        ));
    }
    let k = names.len();
    lines
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
        .map(|(i, line)| {
            let bad = |what: &str| DesignError::config(&origin, format!("line {}: {what}", i + 2));
            let cols: Vec<&str> = line.split(',').collect();
            if cols.len() != 2 * k + 8 {
                return Err(bad(&format!("{} columns, expected {}", cols.len(), 2 * k + 8)));
            }
            let num = |s: &str| s.parse::<f64>().map_err(|_| bad(&format!("`{s}` is not a number")));
            let nums = cols[1..2 * k + 7]
                .iter()
                .map(|s| num(s))
                .collect::<Result<Vec<f64>>>()?;
            let status = cols[2 * k + 7].to_string();
            let f = &nums[2 * k..2 * k + 4];
            Ok(Evaluation {
                index: cols[0].parse().map_err(|_| bad("the index is not a whole number"))?,
                u: nums[..k].to_vec(),
                values: nums[k..2 * k].to_vec(),
                figures: (status == "ok").then_some(FiguresOfMerit {
                    crb_rad: f[0],
                    condition_number: f[1],
                    range_rms_rad: f[2],
                    throughput: f[3],
                }),
                objective: nums[2 * k + 4],
                seconds: nums[2 * k + 5],
                status,
            })
        })
        .collect()
}

fn key(u: &[f64]) -> Vec<u64> {
    u.iter().map(|v| v.to_bits()).collect()
}

/// The log of a running search: rows in memory, appended to the CSV as they come, and the
/// evaluations of an earlier run to replay.
pub struct EvaluationLog {
    path: PathBuf,
    file: Mutex<std::fs::File>,
    rows: Mutex<Vec<Evaluation>>,
    replay: HashMap<Vec<u64>, Evaluation>,
}

impl EvaluationLog {
    /// Starts the log at `path`; with `resume`, the rows already there are kept for replay.
    pub fn create(path: &Path, names: &[String], resume: bool) -> Result<Self> {
        let earlier = if resume && path.exists() {
            read_csv(path, names)?
        } else {
            Vec::new()
        };
        let mut file = std::fs::File::create(path).map_err(|e| DesignError::io(path, e))?;
        writeln!(file, "{}", header(names)).map_err(|e| DesignError::io(path, e))?;
        Ok(Self {
            path: path.to_path_buf(),
            file: Mutex::new(file),
            rows: Mutex::new(Vec::new()),
            replay: earlier.into_iter().map(|e| (key(&e.u), e)).collect(),
        })
    }

    /// An earlier run's evaluation at exactly `u`.
    pub fn replayed(&self, u: &[f64]) -> Option<&Evaluation> {
        self.replay.get(&key(u))
    }

    /// Makes `e`, already computed (a search's start), answer its point like a logged row.
    pub fn remember(&mut self, e: Evaluation) {
        self.replay.entry(key(&e.u)).or_insert(e);
    }

    /// Records an evaluation and appends it to the file; `renumber` gives it the log's next
    /// index (a search's order), else it keeps its own (a sweep's point).
    pub fn record(&self, mut e: Evaluation, renumber: bool) -> Result<Evaluation> {
        let mut rows = self.rows.lock().expect("the log is not poisoned");
        if renumber {
            e.index = rows.len();
        }
        let mut file = self.file.lock().expect("the log file is not poisoned");
        writeln!(file, "{}", row(&e))
            .and_then(|_| file.flush())
            .map_err(|err| DesignError::io(&self.path, err))?;
        rows.push(e.clone());
        Ok(e)
    }

    /// The evaluations so far, in order.
    pub fn rows(&self) -> Vec<Evaluation> {
        self.rows.lock().expect("the log is not poisoned").clone()
    }
}
