//! What a `lantern paper` run was: each stage's wall time, the total, the commit the binary was
//! built from, the machine (CPU model, vector extensions, threads) and the configuration.

use serde_json::json;

use super::Context;

pub struct RunRecord {
    pub stages: Vec<(&'static str, f64)>,
    pub total_wall_s: f64,
    commit: &'static str,
    cpu: String,
    threads: usize,
    configuration: serde_json::Value,
}

impl RunRecord {
    pub fn new(ctx: &Context, stages: Vec<(&'static str, f64)>, total_wall_s: f64) -> Self {
        Self {
            stages,
            total_wall_s,
            commit: env!("LANTERN_COMMIT"),
            cpu: crate::machine::cpu_description(),
            threads: rayon::current_num_threads(),
            configuration: json!({
                "seed": ctx.seed,
                "bpm": ctx.bpm,
                "cache_dir": ctx.cache_dir,
                "recon_samples": ctx.recon_samples,
                "nn_epochs": ctx.nn_epochs,
                "nn_samples": ctx.nn_samples,
                "calib_study_ports": ctx.calib_study_ports,
                "loop_frames": ctx.loop_frames,
                "loop_dr0": ctx.loop_dr0,
                "design_iterations": ctx.design_iterations,
                "design_fast": ctx.design_fast,
                "design_refine_iterations": ctx.design_refine_iterations,
            }),
        }
    }

    /// `summary.json`'s `run`: `stages: [{name, wall_s}]`, the total, commit, machine, configuration.
    pub fn json(&self) -> serde_json::Value {
        let stages: Vec<_> = self
            .stages
            .iter()
            .map(|(name, wall_s)| json!({"name": name, "wall_s": wall_s}))
            .collect();
        json!({
            "stages": stages,
            "total_wall_s": self.total_wall_s,
            "commit": self.commit,
            "machine": {"cpu": self.cpu, "threads": self.threads},
            "configuration": self.configuration,
        })
    }

    /// The report's account of the run: a table of the stages' wall times and the rest in prose.
    pub fn markdown(&self) -> String {
        let mut text = String::from("| stage | wall time (s) |\n|---|---|\n");
        for (name, wall_s) in &self.stages {
            text += &format!("| {name} | {wall_s:.1} |\n");
        }
        text += &format!("| **total** | **{:.1}** |\n\n", self.total_wall_s);
        text += &format!(
            "Commit `{}` on {} with {} threads. Configuration: `{}`.\n",
            self.commit, self.cpu, self.threads, self.configuration
        );
        text
    }
}
