//! End to end through the binary: `lantern model build | eval | info` and `lantern paper`, the
//! files read back with a NumPy-format reader, and bad input refused in one line.

mod common;

use common::{assert_refused, build_model, lantern, scratch, write_f64};

use npyz::WriterBuilder;
use npyz::npz::NpzArchive;

fn read_f64(path: &std::path::Path) -> (Vec<u64>, Vec<f64>) {
    common::read_npy(path)
}

#[test]
fn build_eval_info_round_trip() {
    let dir = scratch("model");
    let model = dir.join("paper.npz");
    let out = lantern(&[
        "model",
        "build",
        "--basis",
        "ideal",
        "--pupil-pixels",
        "40",
        "--modes",
        "9",
        "--seed",
        "3",
        "--out",
        model.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));

    // design.md's format, read with nothing but a NumPy reader.
    let mut npz = NpzArchive::open(&model).unwrap();
    let mut names: Vec<String> = npz.array_names().map(String::from).collect();
    names.sort();
    assert_eq!(names, ["modes", "pupil_amplitude", "to_ports", "wavelength_m"]);
    let check = |npz: &mut NpzArchive<_>, name: &str, descr: &str, shape: &[u64]| {
        let a = npz.by_name(name).unwrap().unwrap();
        assert_eq!(a.dtype().descr(), descr, "{name}");
        assert_eq!(a.shape(), shape, "{name}");
        assert_eq!(a.order(), npyz::Order::C, "{name}");
    };
    check(&mut npz, "pupil_amplitude", "'<f8'", &[40, 40]);
    check(&mut npz, "modes", "'<f8'", &[9, 40, 40]);
    check(&mut npz, "to_ports", "'<c16'", &[19, 1600]);
    check(&mut npz, "wavelength_m", "'<f8'", &[]);

    // Intensities of flat and of a focus term, through the binary and through the formula of
    // design.md evaluated here on the raw arrays.
    let amplitude: Vec<f64> = npz.by_name("pupil_amplitude").unwrap().unwrap().into_vec().unwrap();
    let modes: Vec<f64> = npz.by_name("modes").unwrap().unwrap().into_vec().unwrap();
    let to_ports: Vec<num_complex::Complex64> = npz.by_name("to_ports").unwrap().unwrap().into_vec().unwrap();
    let coefficients = [0.0; 9]
        .into_iter()
        .chain([0.0, 0.0, 0.3, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
        .collect::<Vec<f64>>();
    let c_path = dir.join("c.npy");
    write_f64(&c_path, &[2, 9], &coefficients);
    let y_path = dir.join("y.npy");
    let out = lantern(&[
        "model",
        "eval",
        "--model",
        model.to_str().unwrap(),
        "--coefficients",
        c_path.to_str().unwrap(),
        "--out",
        y_path.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let (shape, y) = read_f64(&y_path);
    assert_eq!(shape, [2, 19]);
    for s in 0..2 {
        let c = &coefficients[s * 9..(s + 1) * 9];
        for n in 0..19 {
            let v: num_complex::Complex64 = (0..1600)
                .map(|p| {
                    let phase: f64 = (0..9).map(|m| c[m] * modes[m * 1600 + p]).sum();
                    to_ports[n * 1600 + p] * num_complex::Complex64::from_polar(amplitude[p], phase)
                })
                .sum();
            assert!((y[s * 19 + n] - v.norm_sqr()).abs() < 1e-13, "sample {s} port {n}");
        }
    }
    let flat_sum: f64 = y[..19].iter().sum();
    assert!(flat_sum < 1.0 && flat_sum > 0.8);

    let out = lantern(&["model", "info", model.to_str().unwrap()]);
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    for needle in [
        "N = 19 ports",
        "M = 9 modes",
        "P = 40",
        &format!("{flat_sum:.6}"),
        "singular values",
        "kept the 19 with the highest effective index",
        "guides 23 LP modes",
    ] {
        assert!(text.contains(needle), "info lacks `{needle}`:\n{text}");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn bad_input_is_refused_in_one_line() {
    let dir = scratch("bad");
    let model = build_model(&dir, 24);
    let m = model.to_str().unwrap();
    let y = dir.join("y.npy");
    let y = y.to_str().unwrap();

    let missing = dir.join("nothing.npy");
    assert_refused(
        &lantern(&[
            "model",
            "eval",
            "--model",
            m,
            "--coefficients",
            missing.to_str().unwrap(),
            "--out",
            y,
        ]),
        &["nothing.npy"],
    );
    assert_refused(
        &lantern(&["model", "info", dir.join("absent.npz").to_str().unwrap()]),
        &["absent.npz"],
    );

    let wrong_m = dir.join("wrong_m.npy");
    write_f64(&wrong_m, &[3, 8], &[0.0; 24]);
    assert_refused(
        &lantern(&[
            "model",
            "eval",
            "--model",
            m,
            "--coefficients",
            wrong_m.to_str().unwrap(),
            "--out",
            y,
        ]),
        &["wrong_m.npy", "coefficients", "[3, 8]", "[S, 9]"],
    );

    let nan = dir.join("nan.npy");
    write_f64(&nan, &[1, 9], &[0.0, 0.1, f64::NAN, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
    assert_refused(
        &lantern(&[
            "model",
            "eval",
            "--model",
            m,
            "--coefficients",
            nan.to_str().unwrap(),
            "--out",
            y,
        ]),
        &["nan.npy", "non-finite", "index 2"],
    );

    let single = dir.join("f32.npy");
    let mut w = npyz::WriteOptions::new()
        .default_dtype()
        .shape(&[1, 9])
        .writer(std::fs::File::create(&single).unwrap())
        .begin_nd()
        .unwrap();
    w.extend([0.0f32; 9]).unwrap();
    w.finish().unwrap();
    assert_refused(
        &lantern(&[
            "model",
            "eval",
            "--model",
            m,
            "--coefficients",
            single.to_str().unwrap(),
            "--out",
            y,
        ]),
        &["f32.npy", "float64", "<f4"],
    );

    // A model file missing an array, and one with the wrong shape.
    let broken = dir.join("broken.npz");
    {
        let mut npz = npyz::npz::NpzWriter::create(&broken).unwrap();
        let mut w = npz
            .array::<f64>("pupil_amplitude", Default::default())
            .unwrap()
            .default_dtype()
            .shape(&[4, 4])
            .begin_nd()
            .unwrap();
        w.extend([1.0; 16]).unwrap();
        w.finish().unwrap();
        let mut w = npz
            .array::<f64>("modes", Default::default())
            .unwrap()
            .default_dtype()
            .shape(&[2, 4, 5])
            .begin_nd()
            .unwrap();
        w.extend([0.0; 40]).unwrap();
        w.finish().unwrap();
    }
    assert_refused(
        &lantern(&["model", "info", broken.to_str().unwrap()]),
        &["broken.npz", "modes", "[2, 4, 5]"],
    );
    assert_refused(
        &lantern(&[
            "model",
            "build",
            "--modes",
            "0",
            "--out",
            dir.join("x.npz").to_str().unwrap(),
        ]),
        &["--modes"],
    );
    assert_refused(
        &lantern(&[
            "model",
            "build",
            "--basis",
            "bpm-output.npz",
            "--out",
            dir.join("x.npz").to_str().unwrap(),
        ]),
        &["bpm-output.npz"],
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

/// `lantern paper --out DIR` on a beam propagation coarse enough for a test (the job defaults to
/// the paper's grid), then `extra`.
fn coarse_paper(dir: &std::path::Path, extra: &[&str]) -> std::process::Output {
    let mut args = vec![
        "paper",
        "--out",
        dir.to_str().unwrap(),
        "--bpm-dx-um",
        "4",
        "--bpm-dz-um",
        "500",
        "--no-cache",
    ];
    args.extend_from_slice(extra);
    lantern(&args)
}

/// What headless Chromium sees of a page once it has loaded.
struct Rendered {
    /// Each image's natural width and height (0 x 0: it did not decode).
    images: Vec<(u64, u64)>,
    /// Each table's body rows.
    table_rows: Vec<u64>,
}

/// The page rendered in headless Chromium. `None` where no Chromium is installed, unless `LANTERN_REQUIRE_CHROMIUM` is
/// set (CI sets it, so that there the check fails rather than skips).
fn rendered_in_chromium(page: &std::path::Path) -> Option<Rendered> {
    let browser = ["chromium", "chromium-browser"].into_iter().find(|b| {
        std::process::Command::new(b)
            .arg("--version")
            .output()
            .is_ok_and(|o| o.status.success())
    });
    let Some(browser) = browser else {
        assert!(
            std::env::var_os("LANTERN_REQUIRE_CHROMIUM").is_none(),
            "LANTERN_REQUIRE_CHROMIUM is set but no chromium is on PATH"
        );
        eprintln!("no chromium on PATH: the report is not rendered (LANTERN_REQUIRE_CHROMIUM makes this an error)");
        return None;
    };
    // A copy of the page that writes what it sees into itself once loaded.
    let probe = "<script>window.addEventListener('load', () => { \
        const images = [...document.images].map(i => [i.naturalWidth, i.naturalHeight]); \
        const tables = [...document.querySelectorAll('table')].map(t => t.querySelectorAll('tbody tr').length); \
        const pre = document.createElement('pre'); pre.id = 'rendered'; \
        pre.textContent = JSON.stringify({images, tables}); document.body.appendChild(pre); });</script>";
    let html = std::fs::read_to_string(page).unwrap();
    let copy = page.with_extension("probe.html");
    std::fs::write(&copy, html.replace("</body>", &format!("{probe}</body>"))).unwrap();
    let profile = page.with_extension("chromium-profile");
    let out = std::process::Command::new(browser)
        .args([
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-quic",
            "--no-first-run",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            "--virtual-time-budget=20000",
            "--dump-dom",
        ])
        .arg(format!("--user-data-dir={}", profile.display()))
        .arg(format!("file://{}", std::fs::canonicalize(&copy).unwrap().display()))
        .output()
        .unwrap();
    let dom = String::from_utf8_lossy(&out.stdout);
    let json = dom
        .split_once("<pre id=\"rendered\">")
        .and_then(|(_, rest)| rest.split_once("</pre>"))
        .map(|(json, _)| json.replace("&amp;", "&"))
        .unwrap_or_else(|| {
            panic!(
                "chromium did not render the page: {}",
                String::from_utf8_lossy(&out.stderr)
            )
        });
    let seen: serde_json::Value = serde_json::from_str(&json).unwrap();
    let images = seen["images"]
        .as_array()
        .unwrap()
        .iter()
        .map(|wh| (wh[0].as_u64().unwrap(), wh[1].as_u64().unwrap()))
        .collect();
    let table_rows = seen["tables"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r.as_u64().unwrap())
        .collect();
    Some(Rendered { images, table_rows })
}

#[test]
fn paper_job_writes_its_report_and_figures() {
    let dir = scratch("paper");
    let out = coarse_paper(
        &dir,
        &[
            // One solve: extrapolating from steps this long breaks (more light out than in, refused).
            "--bpm-single-solve",
            "--recon-samples",
            "300",
            "--nn-samples",
            "2000",
            "--nn-epochs",
            "2",
            "--calib-study-ports",
            "5",
            // Past frame 100, where the lantern loop closes, so that the lantern acts.
            "--loop-frames",
            "150",
            "--loop-dr0",
            "16",
            "--design-iterations",
            "1",
            "--design-fast",
            "ideal",
            "--design-refine-iterations",
            "0",
        ],
    );
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    for f in [
        "report.md",
        "report.html",
        "summary.json",
        "lantern_model.npz",
        "lantern_model.json",
        "psf_flat.png",
        "ports_flat.png",
        "lantern_basis.png",
        "jacobian_singular_values.png",
    ] {
        let meta = std::fs::metadata(dir.join(f)).unwrap_or_else(|_| panic!("{f} missing"));
        assert!(meta.len() > 100, "{f} is empty");
    }
    let report = std::fs::read_to_string(dir.join("report.md")).unwrap();
    assert!(report.contains("## Lantern model") && report.contains("![flat PSF](psf_flat.png)"));
    assert!(report.contains("## BPM lantern") && report.contains("![entrance fields](bpm_basis_intensities.png)"));
    assert!(report.contains("## Reconstruction") && report.contains("| ideal | gradient |"));
    assert!(report.contains("| ideal | nn |") && report.contains("![BPM network training](nn_BPM.loss.png)"));
    assert!(std::fs::metadata(dir.join("nn_ideal.npz")).unwrap().len() > 1000);
    assert!(report.contains("## Closed loop") && report.contains("![Eventual Strehl](loop/eventual_strehl.png)"));
    for f in [
        "loop/strehl.csv",
        "loop/matrix.csv",
        "loop/matrix.png",
        "loop/summary.json",
        "loop/strehl_vs_time.png",
        "loop/eventual_strehl.png",
        "design/search/best.toml",
        "design/search/report.json",
        "design/search/convergence.png",
        "design/search/layouts.png",
        "design/paper_full_model.npz",
        "design/best_full_model.npz",
    ] {
        assert!(std::fs::metadata(dir.join(f)).unwrap().len() > 100, "{f}");
    }
    assert!(report.contains("## Lantern design") && report.contains("![convergence](design/search/convergence.png)"));
    // No table cell of the report is a number that failed.
    for line in report.lines().filter(|l| l.starts_with('|')) {
        assert!(!line.contains("NaN") && !line.contains("inf |"), "{line}");
    }
    // report.html: the same report on one page, every figure embedded, nothing linked.
    let page = std::fs::read_to_string(dir.join("report.html")).unwrap();
    let figures = report.matches("![").count();
    let tables = report.matches("\n|---|").count();
    assert!(figures >= 10 && tables >= 5, "{figures} figures, {tables} tables");
    assert_eq!(page.matches("<img src=\"data:image/png;base64,").count(), figures);
    assert_eq!(page.matches("<img ").count(), figures);
    assert_eq!(page.matches("<table>").count(), tables);
    if let Some(Rendered {
        images,
        table_rows: rows,
    }) = rendered_in_chromium(&dir.join("report.html"))
    {
        assert_eq!(images.len(), figures, "{images:?}");
        assert!(
            images.iter().all(|&(w, h)| w > 0 && h > 0),
            "a figure does not decode: {images:?}"
        );
        assert_eq!(rows.len(), tables, "{rows:?}");
        assert!(rows.iter().all(|&r| r > 0), "a table has no rows: {rows:?}");
    }
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap();
    let lantern_stage = &summary["Lantern model"];
    assert_eq!(lantern_stage["ports"], 19);
    assert_eq!(lantern_stage["jacobian_singular_values"].as_array().unwrap().len(), 9);
    let strehl = summary["Closed loop"]["D/r0=16/single"].as_f64().unwrap();
    assert!(strehl > 0.0 && strehl <= 1.0, "{strehl}");
    // The loop stage measures its own sensitivity (the pyramid alone perturbed), one seed or not.
    let sensitivity = summary["Closed loop"]["D/r0=16/sensitivity"].as_f64().unwrap();
    assert!(sensitivity.is_finite() && sensitivity >= 0.0, "{sensitivity}");
    // Characterization of the BPM lantern from a plan on the ideal one: the entrance basis
    // predicts it several times better than the paper's square basis made on the ideal lantern
    // (measured 1.8e-3 against 1.9e-2 on this coarse propagation); on the ideal lantern as its own
    // bench the square basis is right (9e-5).
    let fits = summary["Characterization"]["fits"].as_array().unwrap();
    let median = |bench: &str, basis: &str| {
        fits.iter()
            .find(|f| f["bench"] == bench && f["basis"] == basis)
            .and_then(|f| f["intensity_median"].as_f64())
            .unwrap_or_else(|| panic!("{bench} / {basis} missing: {fits:?}"))
    };
    assert!(median("BPM", "entrance") < median("BPM", "model") / 3.0, "{fits:?}");
    assert!(median("ideal", "model") < 1e-3, "{fits:?}");
    assert!(report.contains("## Characterization") && report.contains("| BPM | entrance | 50 |"));
    let design = &summary["Lantern design"];
    assert!(design["best"]["full"]["crb_rad"].as_f64().unwrap() > 0.0, "{design}");
    // Both lanterns ran the design's loop at the stage's D/r0, the lantern loop closed.
    for lantern in ["paper", "best"] {
        let strehls = design["loop"][lantern]["eventual_strehl"].as_array().unwrap();
        assert_eq!(strehls.len(), 1, "{design}");
        let s = strehls[0].as_f64().unwrap_or(f64::NAN);
        assert!(s > 0.0 && s <= 1.0, "{lantern}: {s}");
    }
    for config in ["linear", "nn", "gs", "gradient"] {
        let s = summary["Closed loop"][format!("D/r0=16/{config}")]
            .as_f64()
            .unwrap_or(f64::NAN);
        assert!(s > 0.0 && s <= 1.0, "{config}: {s}");
    }
    // The run's record: every stage timed, the stages adding up to within the total, the machine.
    let run = &summary["run"];
    let stages = run["stages"].as_array().unwrap();
    let names: Vec<&str> = stages.iter().map(|s| s["name"].as_str().unwrap()).collect();
    assert_eq!(
        names,
        [
            "lantern model",
            "BPM lantern",
            "reconstruction",
            "characterization",
            "closed loop",
            "lantern design"
        ]
    );
    let stage_sum: f64 = stages.iter().map(|s| s["wall_s"].as_f64().unwrap()).sum();
    let total = run["total_wall_s"].as_f64().unwrap();
    assert!(stages.iter().all(|s| s["wall_s"].as_f64().unwrap() > 0.0), "{run}");
    assert!(stage_sum <= total && total < stage_sum + 5.0, "{run}");
    assert!(run["machine"]["threads"].as_u64().unwrap() >= 1, "{run}");
    assert!(!run["machine"]["cpu"].as_str().unwrap().is_empty(), "{run}");
    assert_eq!(run["configuration"]["loop_frames"], 150, "{run}");
    assert!(
        report.contains("| **total** |"),
        "the report gives the run's total time"
    );
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("stage 6/6: lantern design done in "), "{stderr}");
    std::fs::remove_dir_all(&dir).unwrap();
}

/// A basis extrapolated from steps too long for it puts out more light than it takes in: the
/// BPM stage refuses it, naming the cause and the way out, before any stage builds on it.
#[test]
fn paper_job_refuses_a_basis_with_more_light_out_than_in() {
    let dir = scratch("paper-broken-basis");
    let out = coarse_paper(&dir, &[]);
    assert_eq!(out.status.code(), Some(1));
    let stderr = String::from_utf8_lossy(&out.stderr);
    let error = stderr
        .lines()
        .find(|l| l.starts_with("error:"))
        .unwrap_or_else(|| panic!("{stderr}"));
    for needle in ["BPM lantern", "flat throughput", "passive", "--bpm-single-solve"] {
        assert!(error.contains(needle), "`{error}` should mention `{needle}`");
    }
    assert!(!stderr.contains("stage 3/6"), "{stderr}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[cfg(unix)]
#[test]
fn a_closed_stdout_ends_the_command_without_a_panic() {
    use std::os::unix::process::ExitStatusExt;
    // `lantern ... | head` once the reader has gone: the pipe's read end is closed before the
    // command writes its first line.
    let dir = scratch("closed-pipe");
    let (reader, writer) = std::io::pipe().unwrap();
    drop(reader);
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_lantern"))
        .args([
            "model",
            "build",
            "--basis",
            "ideal",
            "--pupil-pixels",
            "24",
            "--modes",
            "5",
            "--out",
            dir.join("m.npz").to_str().unwrap(),
        ])
        .stdout(writer)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!err.contains("panicked"), "{err}");
    // Ended by SIGPIPE, as a Unix filter is.
    assert_eq!(out.status.signal(), Some(13), "{:?} {err}", out.status);
}

/// `LANTERN_SIMD` narrows the kernels' instruction set (an AVX-512 machine then runs the path of
/// an AVX2-only one): every level gives the same intensities to rounding, and a value it does
/// not know is refused in one line.
#[test]
fn every_simd_level_gives_the_same_intensities() {
    let dir = scratch("simd");
    let model = build_model(&dir, 40);
    let coefficients = dir.join("c.npy");
    let c: Vec<f64> = (0..5 * 9).map(|k| 0.4 * ((k as f64) * 0.77).sin()).collect();
    write_f64(&coefficients, &[5, 9], &c);
    let eval = |level: Option<&str>| {
        let out_path = dir.join(format!("y-{}.npy", level.unwrap_or("auto")));
        let args = [
            "model",
            "eval",
            "--model",
            model.to_str().unwrap(),
            "--coefficients",
            coefficients.to_str().unwrap(),
            "--out",
            out_path.to_str().unwrap(),
        ];
        let out = common::lantern_with_env(&args, &[("LANTERN_SIMD", level)]);
        let y = out.status.success().then(|| read_f64(&out_path).1);
        (out, y)
    };
    let (_, reference) = eval(None);
    let reference = reference.expect("the default level runs");
    for level in ["avx512", "avx2", "baseline"] {
        let (out, y) = eval(Some(level));
        let y = y.unwrap_or_else(|| panic!("{level}: {}", String::from_utf8_lossy(&out.stderr)));
        let worst = y
            .iter()
            .zip(&reference)
            .map(|(a, b)| (a - b).abs() / b.abs().max(1e-3))
            .fold(0.0, f64::max);
        assert!(worst < 1e-10, "{level}: relative difference {worst:e}");
        // The level is honoured: without fused multiply-adds the rounding differs.
        if level == "baseline" && lantern_model::simd::SimdLevel::detected() > lantern_model::simd::SimdLevel::Baseline
        {
            assert!(
                y != reference,
                "LANTERN_SIMD=baseline ran the same kernels as the default"
            );
        }
    }
    let (out, _) = eval(Some("avx1024"));
    assert_refused(&out, &["LANTERN_SIMD", "avx1024", "avx2"]);
    std::fs::remove_dir_all(&dir).unwrap();
}
