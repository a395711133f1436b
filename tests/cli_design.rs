//! End to end through the binary: `lantern design optimize` on the ideal-lantern levels (fast),
//! its report and files, a resumed run that replays its log, `best.toml` taken by `lantern bpm`,
//! `lantern design evaluate` reproducible, a sweep in shards merged, bad input refused in one line.

mod common;

use common::{assert_refused, lantern, lantern_then, scratch};

/// A quick study: the paper's lantern, cladding radius and f-number free, on ideal lanterns.
const STUDY: &str = r#"
pupil_pixels = 24
[[free]]
parameter = "cladding_radius_um"
min = 16.0
max = 20.0
[[free]]
parameter = "f_number"
min = 5.0
max = 8.0
[merit]
range_samples = 4
[search]
method = "nelder-mead"
iterations = 6
[refine]
iterations = 2
[fidelity.fast]
model = "ideal"
unitary_seed = 1
[fidelity.refine]
model = "ideal"
unitary_seed = 3
[fidelity.full]
model = "ideal"
unitary_seed = 2
[sweep]
samples = 5
"#;

/// `lantern design optimize --config CONFIG --out OUT` and the `extra` flags.
fn optimize(config: &std::path::Path, out: &std::path::Path, extra: &[&str]) -> std::process::Output {
    let (config, out) = (config.to_str().unwrap(), out.to_str().unwrap());
    lantern_then(&["design", "optimize", "--config", config, "--out", out], extra)
}

fn json(path: &std::path::Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

#[test]
fn optimize_reports_both_designs_at_both_levels_resumes_and_writes_a_geometry_bpm_takes() {
    let dir = scratch("design-optimize");
    let config = dir.join("study.toml");
    std::fs::write(&config, STUDY).unwrap();
    let out = dir.join("run");
    let run = optimize(&config, &out, &[]);
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    for f in [
        "best.toml",
        "best_design.toml",
        "evaluations.csv",
        "convergence.png",
        "layouts.png",
    ] {
        assert!(out.join(f).exists(), "{f} missing");
    }
    let report = json(&out.join("report.json"));
    for design in ["paper", "best"] {
        for level in ["fast", "refine", "full"] {
            for key in [
                "crb_rad",
                "throughput",
                "range_rms_rad",
                "condition_number",
                "objective",
            ] {
                assert!(
                    report[design][level][key].is_number(),
                    "{design}.{level}.{key}: {report}"
                );
            }
        }
    }
    let objective = |d: &str| report[d]["fast"]["objective"].as_f64().unwrap();
    assert!(
        objective("best") <= objective("paper"),
        "the search never loses the start"
    );
    let evaluations = report["search"]["evaluations"].as_u64().unwrap();
    let rows = std::fs::read_to_string(out.join("evaluations.csv"))
        .unwrap()
        .lines()
        .count() as u64;
    assert_eq!(rows, evaluations + 1, "one CSV row per evaluation, and the header");

    // Resumed: every evaluation replayed from the log, the same answer.
    let again = optimize(&config, &out, &["--resume"]);
    assert!(again.status.success(), "{}", String::from_utf8_lossy(&again.stderr));
    let resumed = json(&out.join("report.json"));
    assert_eq!(resumed["search"]["replayed"], report["search"]["evaluations"]);
    assert_eq!(
        resumed["refine"]["stats"]["replayed"],
        report["refine"]["stats"]["evaluations"]
    );
    assert_eq!(resumed["best_parameters"], report["best_parameters"]);
    // A log kept under another objective is not replayed as if it were this one's.
    let robust = dir.join("robust.toml");
    std::fs::write(&robust, format!("{STUDY}[tolerance]\nrobust_draws = 2\n")).unwrap();
    assert_refused(
        &optimize(&robust, &out, &["--resume"]),
        &["evaluations.csv", "logged with another objective"],
    );
    let robust_out = dir.join("robust");
    let run = optimize(&robust, &robust_out, &["--skip-full"]);
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    assert_eq!(json(&robust_out.join("report.json"))["objective_cases"], 3);

    // best.toml is a geometry `lantern bpm` takes as it is.
    let basis = dir.join("best_basis.npz");
    let bpm = lantern(&[
        "bpm",
        "--geometry",
        out.join("best.toml").to_str().unwrap(),
        "--out",
        basis.to_str().unwrap(),
        "--dx-um",
        "4",
        "--dz-um",
        "2000",
        "--width-um",
        "400",
        "--port",
        "0",
        "--no-cache",
    ]);
    assert!(bpm.status.success(), "{}", String::from_utf8_lossy(&bpm.stderr));
    assert!(basis.exists());
}

#[test]
fn evaluate_is_reproducible_and_sweep_shards_merge() {
    let dir = scratch("design-sweep");
    let config = dir.join("study.toml");
    std::fs::write(&config, STUDY).unwrap();
    let geometry = concat!(env!("CARGO_MANIFEST_DIR"), "/examples/paper-19port.toml");
    let eval = |name: &str| {
        let path = dir.join(name);
        let out = lantern(&[
            "design",
            "evaluate",
            "--geometry",
            geometry,
            "--fidelity",
            "fast",
            "--config",
            config.to_str().unwrap(),
            "--json",
            path.to_str().unwrap(),
        ]);
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        assert!(String::from_utf8_lossy(&out.stdout).contains("Cramer-Rao bound"));
        json(&path)
    };
    assert_eq!(eval("a.json"), eval("b.json"));

    let c = config.to_str().unwrap();
    let o = dir.to_str().unwrap();
    for shard in ["0/2", "1/2"] {
        let out = lantern(&["design", "sweep", "--config", c, "--out", o, "--shard", shard]);
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    }
    let merged = lantern(&["design", "merge", "--config", c, "--out", o, "--shards", "2"]);
    assert!(merged.status.success(), "{}", String::from_utf8_lossy(&merged.stderr));
    let table = std::fs::read_to_string(dir.join("sweep.csv")).unwrap();
    assert_eq!(
        table.lines().count(),
        6,
        "the header and the sweep's 5 designs:\n{table}"
    );
    assert_refused(
        &lantern(&["design", "merge", "--config", c, "--out", o, "--shards", "3"]),
        &["shard 0/3 is missing"],
    );
}

#[test]
fn bad_input_is_refused_in_one_line() {
    let dir = scratch("design-bad");
    let config = dir.join("bad.toml");
    std::fs::write(&config, "[[free]]\nparameter = \"f_number\"\nmin = 7.0\nmax = 8.0\n").unwrap();
    assert_refused(
        &optimize(&config, &dir, &[]),
        &["bad.toml", "f_number", "outside the bounds"],
    );
    let geometry = concat!(env!("CARGO_MANIFEST_DIR"), "/examples/paper-19port.toml");
    assert_refused(
        &lantern(&["design", "evaluate", "--geometry", geometry, "--fidelity", "medium"]),
        &["--fidelity medium"],
    );
    let empty = dir.join("empty.toml");
    std::fs::write(&empty, STUDY.replace("samples = 5", "samples = 0")).unwrap();
    let e = empty.to_str().unwrap();
    assert_refused(
        &lantern(&[
            "design",
            "merge",
            "--config",
            e,
            "--out",
            dir.to_str().unwrap(),
            "--shards",
            "1",
        ]),
        &["empty.toml", "[sweep] samples must be at least 1"],
    );
    let out = lantern(&["design", "sweep", "--config", "x.toml", "--out", "y", "--shard", "2/2"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("0 <= i < n"));
}

/// A design file (the shipped best design) is evaluated whole: its f-number and sensed modes come
/// from the file, and a flag overrides them.
#[test]
fn evaluate_reads_the_design_file_whole() {
    let dir = scratch("design-file");
    let best = concat!(env!("CARGO_MANIFEST_DIR"), "/examples/design-19port-best.toml");
    let run = |extra: &[&str]| {
        let path = dir.join("figures.json");
        let mut args = vec!["design", "evaluate", "--geometry", best, "--fidelity", "ideal"];
        args.extend_from_slice(extra);
        args.extend(["--json", path.to_str().unwrap()]);
        let out = lantern(&args);
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        json(&path)
    };
    let whole = run(&[]);
    let f = whole["f_number"].as_f64().unwrap();
    assert!((f - 6.497787670972013).abs() < 1e-12, "{whole}");
    assert_eq!(whole["sensed_nolls"], serde_json::json!([2, 3, 4, 5, 6, 7, 8, 9, 10]));
    let overridden = run(&["--f-number", "7", "--modes", "4"]);
    assert_eq!(overridden["f_number"], 7.0);
    assert_eq!(overridden["sensed_nolls"], serde_json::json!([2, 3, 4, 5]));
    std::fs::remove_dir_all(&dir).unwrap();
}

/// `design levels`: the paper's design, the sweep's and the search log's best at both levels; the
/// rank correlation it reports is the one levels.csv's bounds give (Spearman's formula, no ties),
/// and a fast level identical to the full one ranks exactly as it does.
#[test]
fn levels_rank_the_same_designs_at_both_levels() {
    let dir = scratch("design-levels");
    let config = dir.join("study.toml");
    std::fs::write(&config, STUDY).unwrap();
    let search = dir.join("search");
    assert!(optimize(&config, &search, &["--skip-full"]).status.success());
    let levels = |config: &std::path::Path, out: &str| {
        let out = dir.join(out);
        let run = lantern(&[
            "design",
            "levels",
            "--config",
            config.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--samples",
            "6",
            "--search-log",
            search.join("evaluations.csv").to_str().unwrap(),
            "--best",
            "2",
        ]);
        assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
        (
            json(&out.join("levels.json")),
            std::fs::read_to_string(out.join("levels.csv")).unwrap(),
        )
    };
    let (summary, csv) = levels(&config, "levels");
    let rows: Vec<Vec<&str>> = csv.lines().skip(1).map(|l| l.split(',').collect()).collect();
    assert_eq!(rows.len(), 1 + 6 + 2, "{csv}");
    assert_eq!(rows[0][0], "paper");
    assert!(
        rows[1][0].starts_with("search ") && rows[2][0].starts_with("search "),
        "{csv}"
    );
    assert!(rows[3][0].starts_with("sweep "), "{csv}");
    // A design the mode solver refuses at either level is listed with its reason, not ranked.
    let rows: Vec<Vec<&str>> = rows.into_iter().filter(|r| r[7] == "ok").collect();
    assert_eq!(rows.len() as u64 + summary["failed_at_a_level"].as_u64().unwrap(), 9);
    assert_eq!(rows.len() as u64, summary["designs"].as_u64().unwrap());
    // Columns: source, 2 parameters, fast CRB, fast T, full CRB, full T, status.
    let column = |k: usize| -> Vec<f64> { rows.iter().map(|r| r[k].parse().unwrap()).collect() };
    let rank = |v: &[f64]| -> Vec<f64> { v.iter().map(|x| v.iter().filter(|y| *y < x).count() as f64).collect() };
    let (fast, full) = (rank(&column(3)), rank(&column(5)));
    let n = rows.len() as f64;
    let d2: f64 = fast.iter().zip(&full).map(|(a, b)| (a - b) * (a - b)).sum();
    let rho = 1.0 - 6.0 * d2 / (n * (n * n - 1.0));
    let reported = summary["crb_rank_correlation"].as_f64().unwrap();
    assert!((reported - rho).abs() < 1e-12, "{reported} vs {rho}");
    let worst = rows
        .iter()
        .map(|r| (r[4].parse::<f64>().unwrap() - r[6].parse::<f64>().unwrap()).abs())
        .fold(0.0, f64::max);
    assert!((summary["worst_throughput_difference"].as_f64().unwrap() - worst).abs() < 1e-15);
    assert!(std::fs::metadata(dir.join("levels/levels.png")).unwrap().len() > 1000);
    // The full level made the fast one: perfect agreement.
    let same = dir.join("same.toml");
    std::fs::write(&same, STUDY.replace("unitary_seed = 2", "unitary_seed = 1")).unwrap();
    let (summary, _) = levels(&same, "same");
    assert_eq!(summary["crb_rank_correlation"], 1.0);
    assert_eq!(summary["worst_throughput_difference"], 0.0);
    assert_eq!(summary["fast_level_steers"], true);
    std::fs::remove_dir_all(&dir).unwrap();
}

/// A beam propagation coarse enough for a test: 4 um across, dz = 2000 um, one solve.
const TINY_BPM: &str =
    "model = \"bpm\"\ndx_um = 4.0\ndz_um = 2000.0\nwidth_um = 400.0\npml_cells = 8\nrichardson = false\n";

/// `STUDY` with its `[search]` iterations, refinement and levels replaced.
fn study_with(iterations: u64, fast: &str, full: &str) -> String {
    let common = STUDY.split("[search]").next().unwrap();
    format!("{common}[search]\niterations = {iterations}\n[fidelity.fast]\n{fast}[fidelity.full]\n{full}")
}

/// Each level's objective takes its floor from the paper's throughput on that level: the paper's
/// design has no throughput shortfall on the full level even where it couples less than on the fast one.
#[test]
fn each_level_is_scored_against_its_own_throughput_floor() {
    let dir = scratch("design-floors");
    let config = dir.join("study.toml");
    std::fs::write(
        &config,
        study_with(2, "model = \"ideal\"\nunitary_seed = 1\n", TINY_BPM),
    )
    .unwrap();
    let out = dir.join("run");
    let run = optimize(&config, &out, &["--no-cache"]);
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    let report = json(&out.join("report.json"));
    let (fast, full) = (&report["paper"]["fast"], &report["paper"]["full"]);
    let throughput = |level: &serde_json::Value| level["throughput"].as_f64().unwrap();
    assert!(
        throughput(full) < throughput(fast),
        "the levels' throughputs differ: {report}"
    );
    for level in [fast, full] {
        let f = |key: &str| level[key].as_f64().unwrap();
        let unpenalised = f("crb_rad").log10() + 0.5 * f("range_rms_rad");
        assert!((f("objective") - unpenalised).abs() < 1e-9, "{level}");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

/// The paper's design is beam-propagated through the port cache, so a resumed study reads it back.
#[test]
fn the_reference_design_goes_through_the_port_cache() {
    let dir = scratch("design-cache");
    let config = dir.join("study.toml");
    std::fs::write(
        &config,
        study_with(1, TINY_BPM, "model = \"ideal\"\nunitary_seed = 2\n"),
    )
    .unwrap();
    let (out, cache) = (dir.join("run"), dir.join("cache"));
    let args = ["--skip-full", "--cache-dir", cache.to_str().unwrap()];
    let run = optimize(&config, &out, &args);
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    let cached = || std::fs::read_dir(&cache).map_or(0, |d| d.count());
    let entries = cached();
    assert!(entries > 0, "the paper's ports are cached");
    let again = optimize(&config, &out, &[&args[..], &["--resume"]].concat());
    assert!(again.status.success(), "{}", String::from_utf8_lossy(&again.stderr));
    assert_eq!(
        cached(),
        entries,
        "the resumed run propagates nothing new into the cache"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

/// `design tolerance` on the ideal level: 25 cases written row by row, the nominal gain the ratio
/// of `design evaluate`'s bounds for the two designs, the f-number's case `design evaluate` at that
/// f-number, fragility as the lowest gain says; `optimize --tolerance` puts the same into its
/// report; a geometry without an f-number is refused.
#[test]
fn tolerance_scores_the_built_lanterns_against_the_reference() {
    let dir = scratch("design-tolerance");
    let config = dir.join("study.toml");
    std::fs::write(&config, STUDY).unwrap();
    let best = concat!(env!("CARGO_MANIFEST_DIR"), "/examples/design-19port-best.toml");
    let out = dir.join("tolerance");
    let run = lantern(&[
        "design",
        "tolerance",
        "--design",
        best,
        "--config",
        config.to_str().unwrap(),
        "--fidelity",
        "full",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    let report = json(&out.join("tolerance.json"));
    let csv = std::fs::read_to_string(out.join("tolerance.csv")).unwrap();
    assert_eq!(csv.lines().count(), 1 + 25);
    assert!(out.join("tolerance.png").is_file());
    let crb = |geometry: &str, extra: &[&str]| {
        let path = dir.join("figures.json");
        let mut args = vec!["design", "evaluate", "--geometry", geometry, "--fidelity", "full"];
        args.extend_from_slice(extra);
        args.extend(["--config", config.to_str().unwrap(), "--json", path.to_str().unwrap()]);
        let out = lantern(&args);
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        json(&path)["figures"]["crb_rad"].as_f64().unwrap()
    };
    let paper = concat!(env!("CARGO_MANIFEST_DIR"), "/examples/paper-19port.toml");
    let reference = crb(paper, &["--f-number", "6.5"]);
    let nominal = crb(best, &[]);
    let gain = report["gain"]["nominal"].as_f64().unwrap();
    assert!(
        (gain - reference / nominal).abs() < 1e-9 * gain,
        "{gain} against {}",
        reference / nominal
    );
    let f_plus = &report["cases"][7];
    assert_eq!(f_plus["case"]["name"], "f-number +");
    let f = f_plus["f_number"].as_f64().unwrap();
    assert!((f - 6.497787670972013 * 1.02).abs() < 1e-9);
    let at_f = crb(best, &["--f-number", &f.to_string()]);
    assert!((f_plus["figures"]["crb_rad"].as_f64().unwrap() - at_f).abs() < 1e-9 * at_f);
    let min = report["gain"]["min"].as_f64().unwrap();
    assert_eq!(report["gain"]["fragile"], min < 1.5);
    // The study's own best, with its tolerance study in the report.
    let study = dir.join("study");
    let run = optimize(&config, &study, &["--tolerance"]);
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    let report = json(&study.join("report.json"));
    assert_eq!(report["tolerance"]["cases"].as_array().unwrap().len(), 25);
    let gain = report["tolerance"]["gain"]["nominal"].as_f64().unwrap();
    let full =
        report["paper"]["full"]["crb_rad"].as_f64().unwrap() / report["best"]["full"]["crb_rad"].as_f64().unwrap();
    assert!((gain - full).abs() < 1e-9 * full, "{gain} against {full}");
    assert_refused(
        &lantern(&[
            "design",
            "tolerance",
            "--design",
            paper,
            "--config",
            config.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ]),
        &["paper-19port.toml", "expected a design"],
    );
    std::fs::remove_dir_all(&dir).unwrap();
}
