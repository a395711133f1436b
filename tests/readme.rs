//! The README's quick start, run as written: every `lantern` line of its first `sh` block, with
//! `quick/` pointed at a scratch folder.

mod common;

use common::{lantern, scratch};

/// The `lantern ...` command lines of the README's "Quick start" block, comments removed.
fn quick_start_commands(readme: &str) -> Vec<String> {
    let section = readme
        .split("## Quick start")
        .nth(1)
        .expect("README.md has a `## Quick start` section");
    let block = section
        .split("```sh")
        .nth(1)
        .and_then(|rest| rest.split("```").next())
        .expect("the quick start has an sh block");
    block
        .lines()
        .map(|line| line.split(" #").next().unwrap_or("").trim())
        .filter(|line| line.starts_with("lantern "))
        .map(str::to_string)
        .collect()
}

#[test]
fn readme_quick_start_runs() {
    let readme = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/README.md")).unwrap();
    let commands = quick_start_commands(&readme);
    assert!(commands.len() >= 4, "the quick start lost its commands: {commands:?}");
    let dir = scratch("readme-quick-start");
    let quick = format!("{}/", dir.display());
    for command in &commands {
        let line = command.replace("quick/", &quick);
        let args: Vec<&str> = line.split_whitespace().skip(1).collect();
        let out = lantern(&args);
        assert!(
            out.status.success(),
            "`{command}` failed: {}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
    assert!(dir.join("mixed/mixed.csv").exists());
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("loop/summary.json")).unwrap()).unwrap();
    let runs = summary["runs"].as_array().unwrap();
    let strehl = |config: &str| {
        runs.iter()
            .find(|r| r["config"] == config)
            .and_then(|r| r["eventual_strehl"].as_f64())
            .unwrap_or_else(|| panic!("no eventual Strehl for {config}"))
    };
    let single = strehl("single");
    assert!(single > 0.0 && single <= 1.0, "single {single}");
    // The lantern as the second sensor corrects the NCPA the pyramid cannot see.
    for config in ["linear", "nn", "gradient"] {
        let s = strehl(config);
        assert!(s > single, "{config} {s} against the pyramid alone {single}");
    }
}
