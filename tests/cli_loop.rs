//! End to end through the binary: `lantern loop` on a small scenario with the command line's
//! overrides (`--dr0`, `--r0-wavelength-m`, `--frames`, `--lantern-photons`, `--model`, `--net`,
//! `--seeds` with lists of photon levels, `--truth-model`, `--photon-share`, `--net-at`),
//! its summary.json, and a bad scenario refused in one line.

mod common;

use common::{assert_refused, lantern, lantern_then, scratch};

/// A 48-pixel pupil, a 20-mode DM, the lantern's model on 24 pixels.
const SMALL: &str = r#"
[telescope]
diameter_m = 10.0
pupil_pixels = 48
wavelength_m = 1.55e-6
[turbulence]
d_over_r0 = [8.0]
[dm]
modes = 20
[pyramid]
modulation_steps = 8
[lantern]
pupil_pixels = 24
[control]
frames = 100
lantern_start_frame = 10
[ncpa]
nolls = [4]
rad = [0.3]
"#;

/// A scratch folder named `name` holding the small scenario, and the scenario's path.
fn small_scenario(name: &str) -> (std::path::PathBuf, std::path::PathBuf) {
    let dir = scratch(name);
    let config = dir.join("small.toml");
    std::fs::write(&config, SMALL).unwrap();
    (dir, config)
}

/// A run's `summary.json`.
fn summary_of(out: &std::path::Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap()
}

/// `lantern loop --config CONFIG --out OUT` with `rest`.
fn run_loop(config: &std::path::Path, out: &std::path::Path, rest: &[&str]) -> std::process::Output {
    let (config, out) = (config.to_str().unwrap(), out.to_str().unwrap());
    lantern_then(&["loop", "--config", config, "--out", out], rest)
}

fn succeeds(out: std::process::Output) -> String {
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// `lantern nn train` for one epoch on `samples` frames of `model` (a sixth as many to test) into
/// `out`, with the training options `extra` (`--flux-matched`, `--photons P`).
fn train_one_epoch(model: &std::path::Path, out: &std::path::Path, samples: usize, extra: &[&str]) {
    let (samples, tests) = (samples.to_string(), (samples / 6).max(1).to_string());
    let args = [
        "nn",
        "train",
        "--model",
        model.to_str().unwrap(),
        "--samples",
        &samples,
        "--test-samples",
        &tests,
        "--epochs",
        "1",
        "--out",
        out.to_str().unwrap(),
    ];
    succeeds(lantern_then(&args, extra));
}

#[test]
fn loop_runs_with_the_command_lines_overrides() {
    let (dir, config) = small_scenario("loop");
    let s = |p: &std::path::Path| p.to_str().unwrap().to_owned();
    let (model, net, out) = (dir.join("m.npz"), dir.join("net.npz"), dir.join("out"));
    succeeds(lantern(&[
        "model",
        "build",
        "--pupil-pixels",
        "24",
        "--out",
        &s(&model),
    ]));
    train_one_epoch(&model, &net, 300, &["--flux-matched"]);
    let printed = succeeds(lantern(&[
        "loop",
        "--config",
        &s(&config),
        "--out",
        &s(&out),
        "--configs",
        "single,linear,nn,gradient",
        "--model",
        &s(&model),
        "--net",
        &s(&net),
        "--lantern-photons",
        "1000",
        "--r0-wavelength-m",
        "1.55e-6",
        "--dr0",
        "2,4",
        "--frames",
        "40",
    ]));
    assert!(printed.contains("eventual Strehl"), "{printed}");
    let summary = summary_of(&out);
    let runs = summary["runs"].as_array().unwrap();
    assert_eq!(runs.len(), 8, "4 configurations at 2 D/r0");
    for r in runs {
        assert_eq!(r["frames"], 40, "{r}");
        // D/r0 given at the sensing wavelength is the D/r0 there.
        assert_eq!(r["d_over_r0"], r["d_over_r0_at_sensing"], "{r}");
        let strehl = r["eventual_strehl"].as_f64().unwrap();
        assert!(strehl > 0.0 && strehl <= 1.0, "{r}");
    }
    let scenario = &summary["scenario"];
    assert_eq!(scenario["turbulence"]["r0_wavelength_m"], 1.55e-6);
    assert_eq!(scenario["turbulence"]["d_over_r0"], serde_json::json!([2.0, 4.0]));
    assert_eq!(scenario["lantern"]["photons"], 1000.0);
    assert_eq!(scenario["lantern"]["model"], s(&model));
    assert_eq!(scenario["lantern"]["network"], s(&net));
    assert!(out.join("strehl.csv").exists());

    // The gradient solve starts from the linear reading by default, whether a network is given or
    // not; `lantern.gradient_start = "network"` starts it from the network's, and needs one.
    let gradient_strehl = |out: &std::path::Path| -> Vec<f64> {
        summary_of(out)["runs"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|r| r["config"] == "gradient")
            .map(|r| r["eventual_strehl"].as_f64().unwrap())
            .collect()
    };
    let rerun = |config: &std::path::Path, net: Option<&std::path::Path>, out: &std::path::Path| {
        let mut args = vec![
            "loop".to_string(),
            "--config".into(),
            s(config),
            "--out".into(),
            s(out),
            "--configs".into(),
            "single,gradient".into(),
            "--model".into(),
            s(&model),
            "--lantern-photons".into(),
            "1000".into(),
            "--r0-wavelength-m".into(),
            "1.55e-6".into(),
            "--dr0".into(),
            "2,4".into(),
            "--frames".into(),
            "40".into(),
        ];
        if let Some(net) = net {
            args.extend(["--net".into(), s(net)]);
        }
        lantern(&args.iter().map(String::as_str).collect::<Vec<_>>())
    };
    let without_net = dir.join("without-net");
    succeeds(rerun(&config, None, &without_net));
    assert_eq!(
        gradient_strehl(&without_net),
        gradient_strehl(&out),
        "the default start is the linear reading"
    );
    let from_network = dir.join("network-start.toml");
    std::fs::write(
        &from_network,
        SMALL.replace("pupil_pixels = 24", "pupil_pixels = 24\ngradient_start = \"network\""),
    )
    .unwrap();
    let network_out = dir.join("network-start");
    succeeds(rerun(&from_network, Some(&net), &network_out));
    assert_ne!(
        gradient_strehl(&network_out),
        gradient_strehl(&out),
        "the network's start is another start"
    );
    assert_refused(
        &rerun(&from_network, None, &dir.join("no-net")),
        &["gradient_start", "--net"],
    );

    // `--sensitivity` adds the perturbed pyramid alone to a one-seed run, which otherwise has none.
    let sensitivity_of = |out: &std::path::Path| summary_of(out)["matrix"]["loop_sensitivity"].clone();
    assert_eq!(sensitivity_of(&out), serde_json::json!([]), "measured only when asked");
    let with_sensitivity = dir.join("with-sensitivity");
    succeeds(lantern(&[
        "loop",
        "--config",
        &s(&config),
        "--out",
        &s(&with_sensitivity),
        "--configs",
        "single",
        "--model",
        &s(&model),
        "--dr0",
        "2,4",
        "--frames",
        "40",
        "--sensitivity",
    ]));
    let measured = sensitivity_of(&with_sensitivity);
    let measured = measured.as_array().unwrap();
    assert_eq!(measured.len(), 2, "one per D/r0: {measured:?}");
    assert!(
        measured.iter().all(|m| m["rms_difference"].as_f64().unwrap() >= 0.0),
        "{measured:?}"
    );

    // A network trained on absolute intensities does not read what the loop feeds it.
    let absolute = dir.join("absolute.npz");
    train_one_epoch(&model, &absolute, 100, &[]);
    assert_refused(
        &lantern(&[
            "loop",
            "--config",
            &s(&config),
            "--out",
            &s(&dir.join("absolute-out")),
            "--configs",
            "single,nn",
            "--model",
            &s(&model),
            "--net",
            &s(&absolute),
            "--frames",
            "10",
        ]),
        &["--flux-matched", "network"],
    );

    let bad = dir.join("bad.toml");
    std::fs::write(&bad, SMALL.replace("modes = 20", "modes = 20\nactuators = 4")).unwrap();
    assert_refused(
        &lantern(&["loop", "--config", &s(&bad), "--out", &s(&dir.join("bad-out"))]),
        &["bad.toml", "actuators"],
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

/// A model whose pupil transmits nothing (its amplitude <= 0 everywhere) is refused in one line
/// naming the file and the array.
#[test]
fn a_model_with_a_dark_pupil_is_refused() {
    use lantern_model::LanternModel;
    use lantern_model::model_file::{load_model, save_model};

    let (dir, config) = small_scenario("loop-dark-pupil");
    let model = common::build_model(&dir, 24);
    let built = load_model(&model).unwrap();
    let negated: Vec<f64> = built.pupil_amplitude().iter().map(|a| -a).collect();
    let dark = LanternModel::from_ports(
        24,
        negated,
        built.modes().to_vec(),
        built.to_ports(),
        built.wavelength_m(),
    )
    .unwrap();
    let path = dir.join("dark.npz");
    save_model(&dark, &path).unwrap();
    let s = |p: &std::path::Path| p.to_str().unwrap().to_owned();
    assert_refused(
        &lantern(&[
            "loop",
            "--config",
            &s(&config),
            "--model",
            &s(&path),
            "--out",
            &s(&dir.join("out")),
        ]),
        &["dark.npz", "`pupil_amplitude`", "<= 0 everywhere"],
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

/// The same seed gives the same loop whatever the number of threads: strehl.csv byte for byte
/// with one thread and with two.
#[test]
fn the_loop_does_not_depend_on_the_thread_count() {
    let (dir, config) = small_scenario("loop-threads");
    let run = |threads: &str| {
        let out = dir.join(format!("out-{threads}"));
        let args = [
            "loop",
            "--config",
            config.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--configs",
            "single,linear,gradient",
            "--frames",
            "30",
            "--seed",
            "3",
        ];
        succeeds(common::lantern_with_env(&args, &[("RAYON_NUM_THREADS", Some(threads))]));
        let summary = summary_of(&out);
        // Every run's eventual Strehl to the last bit (strehl.csv rounds to 6 decimals).
        let eventual: Vec<f64> = summary["runs"]
            .as_array()
            .unwrap()
            .iter()
            .map(|r| r["eventual_strehl"].as_f64().unwrap())
            .collect();
        (std::fs::read_to_string(out.join("strehl.csv")).unwrap(), eventual)
    };
    let (one, two) = (run("1"), run("2"));
    assert!(one.0.lines().count() > 30, "{}", one.0);
    assert_eq!(one.1.len(), 3);
    assert_eq!(one, two, "the loop differs between 1 and 2 threads");
    std::fs::remove_dir_all(&dir).unwrap();
}

/// `--seeds` and `--lantern-photons` lists run the whole matrix: matrix.csv's differences are the
/// eventual Strehls recomputed from strehl.csv (the mean of the last 40 % of a short run), the
/// pyramid alone's run (which does not see the lantern) serves every lantern photon level and
/// differs between seeds, summary.json counts what the CSV holds, the loop's sensitivity and each
/// cell's mean and standard error are those of the CSV's runs; a photon level of 0 is refused.
#[test]
fn seeds_and_photon_levels_run_the_whole_matrix() {
    let (dir, config) = small_scenario("loop-matrix");
    let out = dir.join("out");
    let args = |photons: &str| {
        vec![
            "loop".to_string(),
            "--config".into(),
            config.to_str().unwrap().into(),
            "--out".into(),
            out.to_str().unwrap().into(),
            "--configs".into(),
            "single,linear".into(),
            "--frames".into(),
            "30".into(),
            "--dr0".into(),
            "4,8".into(),
            "--seeds".into(),
            "1,2".into(),
            "--lantern-photons".into(),
            photons.into(),
        ]
    };
    let run = |photons: &str| {
        let a = args(photons);
        lantern(&a.iter().map(String::as_str).collect::<Vec<_>>())
    };
    let printed = succeeds(run("inf,200"));
    assert!(printed.contains("matrix (2 seeds x 2 photon levels)"), "{printed}");
    // strehl.csv: frame,config,d_over_r0,seed,lantern_photons,strehl
    let mut series: std::collections::BTreeMap<(String, String, String, String), Vec<f64>> = Default::default();
    for line in std::fs::read_to_string(out.join("strehl.csv")).unwrap().lines().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        let key = (f[1].to_string(), f[2].to_string(), f[3].to_string(), f[4].to_string());
        series.entry(key).or_default().push(f[5].parse().unwrap());
    }
    assert_eq!(series.len(), 2 * 2 * 2 * 2, "configs x D/r0 x seeds x photon levels");
    let eventual = |s: &[f64]| s[s.len() - 12..].iter().sum::<f64>() / 12.0;
    let key = |c: &str, d: &str, seed: &str, p: &str| (c.to_string(), d.to_string(), seed.to_string(), p.to_string());
    for d in ["4", "8"] {
        for seed in ["1", "2"] {
            assert_eq!(
                series[&key("single", d, seed, "inf")],
                series[&key("single", d, seed, "200")]
            );
        }
        assert_ne!(
            series[&key("single", d, "1", "inf")],
            series[&key("single", d, "2", "inf")]
        );
        assert_ne!(
            series[&key("linear", d, "1", "inf")],
            series[&key("linear", d, "1", "200")],
            "photon noise"
        );
    }
    let matrix = std::fs::read_to_string(out.join("matrix.csv")).unwrap();
    let rows: Vec<Vec<&str>> = matrix.lines().skip(1).map(|l| l.split(',').collect()).collect();
    assert_eq!(rows.len(), 2 * 2 * 2, "one linear run a seed, photon level and D/r0");
    let mut below = 0;
    for r in &rows {
        // config,seed,lantern_photons,d_over_r0,eventual,single,difference,single_perturbed,tripped_at,...
        let (lin, single) = (
            &series[&key("linear", r[3], r[1], r[2])],
            &series[&key("single", r[3], r[1], r[2])],
        );
        let difference: f64 = r[6].parse().unwrap();
        assert!((difference - (eventual(lin) - eventual(single))).abs() < 1e-5, "{r:?}");
        below += usize::from(difference < -0.005);
    }
    let summary = summary_of(&out);
    assert_eq!(summary["matrix"]["runs"], 8);
    assert_eq!(summary["matrix"]["below_single"], below);
    // The loop's sensitivity: the RMS over seeds of the perturbed pyramid alone minus the pyramid
    // alone, one perturbed run a seed and D/r0 whatever the photon level.
    for (i, d) in ["4", "8"].iter().enumerate() {
        let pairs: Vec<(f64, f64)> = rows
            .iter()
            .filter(|r| r[3] == *d && r[2] == "inf")
            .map(|r| (r[5].parse().unwrap(), r[7].parse().unwrap()))
            .collect();
        assert_eq!(pairs.len(), 2);
        let rms = (pairs.iter().map(|(s, p)| (p - s).powi(2)).sum::<f64>() / 2.0).sqrt();
        let reported = summary["matrix"]["loop_sensitivity"][i]["rms_difference"]
            .as_f64()
            .unwrap();
        assert!((reported - rms).abs() < 1e-5, "D/r0 {d}: {reported} vs {rms}");
        assert!(reported > 0.0, "D/r0 {d}: the perturbed run is the unperturbed one");
        let other: Vec<&str> = rows
            .iter()
            .filter(|r| r[3] == *d && r[2] == "200")
            .map(|r| r[7])
            .collect();
        let same: Vec<&str> = rows
            .iter()
            .filter(|r| r[3] == *d && r[2] == "inf")
            .map(|r| r[7])
            .collect();
        assert_eq!(other, same, "the perturbed pyramid alone serves every photon level");
    }
    // matrix_cells.csv: each cell's mean difference and standard error over the two seeds.
    let cell_rows = std::fs::read_to_string(out.join("matrix_cells.csv")).unwrap();
    let cell_rows: Vec<Vec<&str>> = cell_rows.lines().skip(1).map(|l| l.split(',').collect()).collect();
    assert_eq!(cell_rows.len(), 4, "one cell a photon level and D/r0");
    assert_eq!(summary["matrix"]["cells"], 4);
    let mut losing = 0;
    for c in &cell_rows {
        // config,lantern_photons,d_over_r0,seeds,mean_difference,standard_error,worst,sensitivity,guarded,loses
        let d: Vec<f64> = rows
            .iter()
            .filter(|r| r[2] == c[1] && r[3] == c[2])
            .map(|r| r[6].parse().unwrap())
            .collect();
        let mean = (d[0] + d[1]) / 2.0;
        let standard_error = (d[0] - d[1]).abs() / 2.0;
        let (m, se): (f64, f64) = (c[4].parse().unwrap(), c[5].parse().unwrap());
        assert!(
            (m - mean).abs() < 1e-5 && (se - standard_error).abs() < 1e-5,
            "{c:?}: {mean} {standard_error}"
        );
        let loses = mean < -0.005 && mean + 2.0 * standard_error < -0.005;
        assert_eq!(c[9], loses.to_string(), "{c:?}");
        losing += usize::from(loses);
    }
    assert_eq!(summary["matrix"]["cells_losing"], losing);
    assert_eq!(summary["runs"].as_array().unwrap().len(), 16);
    assert!(out.join("matrix.png").is_file());
    assert_refused(&run("200,200"), &["photon level is repeated"]);
    let refused = run("inf,0");
    assert_eq!(refused.status.code(), Some(2), "a clap usage error");
    assert!(String::from_utf8_lossy(&refused.stderr).contains("expected photons per frame > 0, or inf"));
    std::fs::remove_dir_all(&dir).unwrap();
}

/// `--truth-model`: another lantern makes the ports that `--model` reads. The model misses them
/// and the misfit guard sets the lantern aside on every frame of the lantern loop; a truth on
/// another pupil is refused in one line that says why.
#[test]
fn a_truth_lantern_that_is_not_the_model_is_set_aside_or_refused() {
    let (dir, config) = small_scenario("loop-truth");
    let s = |p: &std::path::Path| p.to_str().unwrap().to_owned();
    let model = common::build_model(&dir, 24);
    let ideal = |pixels: &str, seed: &str, name: &str| {
        let path = dir.join(name);
        let args = [
            "model",
            "build",
            "--pupil-pixels",
            pixels,
            "--seed",
            seed,
            "--out",
            &s(&path),
        ];
        succeeds(lantern(&args));
        path
    };
    let other = ideal("24", "2", "other.npz");
    let coarse = ideal("12", "1", "coarse.npz");
    let out = dir.join("out");
    let run = |truth: &std::path::Path| {
        lantern(&[
            "loop",
            "--config",
            &s(&config),
            "--model",
            &s(&model),
            "--truth-model",
            &s(truth),
            "--configs",
            "single,linear",
            "--out",
            &s(&out),
        ])
    };
    succeeds(run(&other));
    let summary = summary_of(&out);
    assert!(
        summary["scenario"]["lantern"]["truth_model"]
            .as_str()
            .unwrap()
            .ends_with("other.npz")
    );
    let linear = summary["runs"]
        .as_array()
        .unwrap()
        .iter()
        .find(|r| r["config"] == "linear")
        .unwrap();
    assert_eq!(linear["guard_frames"]["misfit"], 90, "{linear}");
    assert_refused(&run(&coarse), &["truth lantern", "same ports and aperture"]);
    std::fs::remove_dir_all(&dir).unwrap();
}

/// `--photon-share`: one photon budget split between the sensors. At a finite level the pyramid
/// counts photons too, the whole budget alone and the rest beside the lantern (summary.json says
/// how many), so its runs differ from the noise-free level's; a share outside (0, 1) is refused.
#[test]
fn a_shared_photon_budget_puts_photon_noise_on_the_pyramid() {
    let (dir, config) = small_scenario("loop-budget");
    let out = dir.join("out");
    let run = |share: &str| {
        let rest = ["--configs", "single,linear", "--frames", "30", "--seeds", "1"];
        run_loop(
            &config,
            &out,
            &[&rest[..], &["--lantern-photons", "200,inf", "--photon-share", share]].concat(),
        )
    };
    let printed = succeeds(run("0.25"));
    assert!(
        printed.contains("one photon budget of 800 a frame: the lantern 200, the pyramid 600 beside it and 800 alone"),
        "{printed}"
    );
    let summary = summary_of(&out);
    let runs = summary["runs"].as_array().unwrap();
    let pyramid_photons = |config: &str, level: serde_json::Value| {
        let run = runs
            .iter()
            .find(|r| r["config"] == config && r["lantern_photons"] == level)
            .unwrap();
        (run["pyramid_photons"].clone(), run["eventual_strehl"].as_f64().unwrap())
    };
    let (alone, noisy) = pyramid_photons("single", serde_json::json!(200.0));
    let (beside, _) = pyramid_photons("linear", serde_json::json!(200.0));
    let (clean_photons, clean) = pyramid_photons("single", serde_json::Value::Null);
    assert_eq!((alone, beside), (serde_json::json!(800.0), serde_json::json!(600.0)));
    assert_eq!(clean_photons, serde_json::Value::Null);
    assert_ne!(
        noisy, clean,
        "the pyramid alone at 800 photons is not the noise-free one"
    );
    assert_eq!(summary["scenario"]["lantern"]["photon_share"], 0.25);
    assert_refused(&run("1"), &["photon_share", "(0, 1)"]);
    let no_budget = run_loop(
        &config,
        &out,
        &["--frames", "30", "--lantern-photons", "inf", "--photon-share", "0.25"],
    );
    assert_refused(&no_budget, &["photon_share", "finite photon level"]);
    std::fs::remove_dir_all(&dir).unwrap();
}

/// `lantern.gradient_noise_stop`: with photon noise the gradient solve stops where the ports are
/// explained to within it, so the gradient loop ends elsewhere than the one solved to
/// convergence; noise free the two are the same run.
#[test]
fn the_gradient_noise_stop_acts_only_on_noisy_ports() {
    let dir = scratch("loop-noise-stop");
    let eventual = |stop: bool, photons: &str| {
        let config = dir.join(format!("small-{stop}.toml"));
        let text = SMALL.replace("[lantern]\n", &format!("[lantern]\ngradient_noise_stop = {stop}\n"));
        std::fs::write(&config, text).unwrap();
        let out = dir.join(format!("out-{stop}-{photons}"));
        let rest = [
            "--configs",
            "single,gradient",
            "--frames",
            "40",
            "--lantern-photons",
            photons,
        ];
        succeeds(run_loop(&config, &out, &rest));
        let summary = summary_of(&out);
        let run = summary["runs"]
            .as_array()
            .unwrap()
            .iter()
            .find(|r| r["config"] == "gradient")
            .unwrap()
            .clone();
        assert_eq!(summary["scenario"]["lantern"]["gradient_noise_stop"], stop);
        run["eventual_strehl"].as_f64().unwrap()
    };
    assert_eq!(eventual(true, "inf"), eventual(false, "inf"));
    assert_ne!(eventual(true, "50"), eventual(false, "50"));
    std::fs::remove_dir_all(&dir).unwrap();
}

/// `--net-at P=NET`: the `nn` configuration at photon level P reads its own network and every
/// other level `--net`'s: each level's runs are those of a loop given that level's network alone,
/// and summary.json's scenario records both. A level with no network is refused, as are a network
/// at a level the study does not run, a level given twice, a per-level network trained on
/// absolute intensities or at another photon level, and a malformed `--net-at`.
#[test]
fn each_photon_level_reads_its_own_network() {
    let (dir, config) = small_scenario("loop-net-at");
    let s = |p: &std::path::Path| p.to_str().unwrap().to_owned();
    let model = common::build_model(&dir, 24);
    let (first, second, absolute) = (dir.join("a.npz"), dir.join("b.npz"), dir.join("abs.npz"));
    train_one_epoch(&model, &first, 300, &["--flux-matched"]);
    train_one_epoch(&model, &second, 120, &["--flux-matched"]);
    train_one_epoch(&model, &absolute, 120, &[]);
    let nn_strehl = |name: &str, networks: &[&str]| {
        let out = dir.join(name);
        let mut rest = vec![
            "--configs",
            "single,nn",
            "--frames",
            "30",
            "--lantern-photons",
            "inf,200",
        ];
        rest.extend_from_slice(&["--model", model.to_str().unwrap()]);
        rest.extend_from_slice(networks);
        succeeds(run_loop(&config, &out, &rest));
        let summary = summary_of(&out);
        let recorded = summary["scenario"]["lantern"]["networks_at_photons"].clone();
        let level = |photons: serde_json::Value| {
            summary["runs"]
                .as_array()
                .unwrap()
                .iter()
                .find(|r| r["config"] == "nn" && r["lantern_photons"] == photons)
                .unwrap()["eventual_strehl"]
                .as_f64()
                .unwrap()
        };
        (
            level(serde_json::Value::Null),
            level(serde_json::json!(200.0)),
            recorded,
        )
    };
    let (a, b) = (s(&first), s(&second));
    let at = format!("200={b}");
    let mixed = nn_strehl("mixed", &["--net", &a, "--net-at", &at]);
    let only_a = nn_strehl("a", &["--net", &a]);
    let only_b = nn_strehl("b", &["--net", &b]);
    assert_eq!((mixed.0, mixed.1), (only_a.0, only_b.1));
    assert_ne!(only_a.0, only_b.0, "the two networks read the noise-free ports alike");
    assert_ne!(only_a.1, only_b.1, "the two networks read the 200-photon ports alike");
    assert_eq!(mixed.2, serde_json::json!([{"photons": 200.0, "network": b}]));
    let refused = |name: &str, networks: &[&str], needle: &str| {
        let mut rest = vec![
            "--configs",
            "single,nn",
            "--frames",
            "30",
            "--model",
            model.to_str().unwrap(),
        ];
        rest.extend_from_slice(&["--lantern-photons", "inf,200"]);
        rest.extend_from_slice(networks);
        assert_refused(&run_loop(&config, &dir.join(name), &rest), &[needle]);
    };
    refused(
        "unused",
        &["--net", &a, "--net-at", &format!("50={b}")],
        "no photon level of the study is 50",
    );
    refused("twice", &["--net", &a, "--net-at", &at, "--net-at", &at], "given twice");
    refused(
        "absolute",
        &["--net", &a, "--net-at", &format!("200={}", s(&absolute))],
        "--flux-matched",
    );
    // A network trained at 200 photons serves that level and is refused for another.
    let trained_200 = dir.join("c.npz");
    train_one_epoch(&model, &trained_200, 60, &["--flux-matched", "--photons", "200"]);
    let (model_path, out) = (s(&model), s(&trained_200));
    let with_levels = |levels: &str, at: &str| {
        let rest = [
            "--configs",
            "single,nn",
            "--frames",
            "30",
            "--model",
            &model_path,
            "--net",
            &a,
        ];
        run_loop(
            &config,
            &dir.join(format!("trained-{levels}")),
            &[&rest[..], &["--lantern-photons", levels, "--net-at", at]].concat(),
        )
    };
    succeeds(with_levels("inf,200", &format!("200={out}")));
    assert_refused(
        &with_levels("inf,50", &format!("50={out}")),
        &["trained at 200 photons a frame but given for 50"],
    );
    let missing = run_loop(
        &config,
        &dir.join("missing"),
        &[
            "--configs",
            "single,nn",
            "--model",
            &s(&model),
            "--lantern-photons",
            "200",
            "--net-at",
            &format!("50={b}"),
        ],
    );
    assert_refused(&missing, &["trained weights at 200 photons"]);
    let malformed = run_loop(&config, &dir.join("bad"), &["--net-at", "0=x.npz"]);
    assert_eq!(malformed.status.code(), Some(2), "a clap usage error");
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Every run's `strehl_drift` in summary.json is its eventual Strehl (the last 40 % of a short
/// run) minus its mean over the 100 frames from the lantern's start, recomputed here from
/// strehl.csv; null where the run is too short for both windows.
#[test]
fn each_run_reports_how_far_its_strehl_drifts() {
    let (dir, config) = small_scenario("cli-loop-drift");
    let out = dir.join("long");
    succeeds(run_loop(&config, &out, &["--configs", "single", "--frames", "300"]));
    let summary = summary_of(&out);
    let drift = summary["runs"][0]["strehl_drift"].as_f64().unwrap();
    let csv = std::fs::read_to_string(out.join("strehl.csv")).unwrap();
    let strehl: Vec<f64> = csv
        .lines()
        .skip(1)
        .map(|l| l.rsplit(',').next().unwrap().parse().unwrap())
        .collect();
    assert_eq!(strehl.len(), 300);
    let mean = |s: &[f64]| s.iter().sum::<f64>() / s.len() as f64;
    let expected = mean(&strehl[180..]) - mean(&strehl[10..110]);
    assert!((drift - expected).abs() < 1e-6, "{drift} against {expected}");
    let short = dir.join("short");
    succeeds(run_loop(&config, &short, &["--configs", "single"]));
    assert!(summary_of(&short)["runs"][0]["strehl_drift"].is_null());
    std::fs::remove_dir_all(&dir).unwrap();
}
