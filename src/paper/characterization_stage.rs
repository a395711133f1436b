//! Stage 4: characterization (the paper's section 3.4) of the beam-propagated lantern from a plan
//! made on the ideal one, as a bench would be: the plan (2 N^2 probes of at most 1 rad RMS over
//! Noll 2..19) on the ideal lantern's optics, the bench the BPM stage's lantern (its `bpm_basis.npz`
//! made into a model of the 18 modes, no new propagation) with 0.1 % read noise, the fit, and the fitted lantern's port intensities against the bench's
//! on new screens (in the probed modes, and with higher-order content up to Noll 100). Beside the
//! default entrance basis, the paper's square basis on the same bench, and both on the ideal
//! lantern as its own bench; then the solver study at one trial.

use lantern_calib::screen_comparison::{ScreenSpec, compare_on_screens};
use lantern_calib::simulation::{BenchNoise, simulate_intensities};
use lantern_calib::{Characterization, ProbeSet, SolveOptions, characterize, stream_seed};
use lantern_model::model_comparison::ModelComparison;
use lantern_model::model_file::save_model;
use lantern_model::{Injection, LanternModel};
use serde_json::json;

use super::{Context, Section, figure};
use crate::cli_error::CliError;
use crate::commands::calib::{
    BasisChoice, PlanSettings, make_plan, relative_uncertainty, study, study_table, write_fit,
};
use crate::commands::model::{build_from_basis_file, build_ideal};
use lantern_calib::entrance_basis::DEFAULT_EXTRA_ELEMENTS;

const STROKE_RAD: f64 = 1.0;
const READ_NOISE: f64 = 1e-3;
/// Sensed modes, Noll 2..19 (N - 1 for 19 ports).
const MODES: usize = 18;
/// New screens of each comparison, RMS uniform in [0.1, 1] rad.
const TEST_SCREENS: usize = 300;
const TEST_RMS_RAD: (f64, f64) = (0.1, 1.0);
/// Higher-order content of the beyond-the-probed-modes screens: RMS (rad) up to Noll 100.
const HIGHER_ORDER_RMS_RAD: [f64; 2] = [0.1, 0.3];
const HIGHER_ORDER_LAST_NOLL: usize = 100;

/// One fit and how well it predicts its bench.
struct BenchFit {
    bench: &'static str,
    basis: BasisChoice,
    elements: usize,
    fit: Characterization,
    fitted: LanternModel,
    seconds: f64,
    in_modes: ModelComparison,
    higher_order: Vec<ModelComparison>,
}

fn fit_bench(
    ctx: &Context,
    optics: &LanternModel,
    bench: &LanternModel,
    bench_name: &'static str,
    basis: BasisChoice,
) -> Result<BenchFit, CliError> {
    let n = optics.n_ports();
    let settings = PlanSettings {
        probes: 2 * n * n,
        basis,
        stroke_rad: STROKE_RAD,
        extra_elements: DEFAULT_EXTRA_ELEMENTS,
        f_number: Injection::default().f_number,
        seed: ctx.seed,
    };
    let made = make_plan("ideal lantern", optics, &settings)?;
    let noise = BenchNoise {
        read_noise: READ_NOISE,
        photons: None,
        seed: ctx.seed,
    };
    let y = simulate_intensities(bench, &made.plan.commands, noise)?;
    let elements = made.plan.elements;
    let probes = ProbeSet::new("simulated bench", n, elements, made.plan.fields.clone(), y)?;
    let start = std::time::Instant::now();
    let fit = characterize("simulated bench", &probes, SolveOptions::default())?;
    let seconds = start.elapsed().as_secs_f64();
    let fitted = made.coordinates.followed_by(&fit.propagation, n)?;
    let screens = ScreenSpec::in_modes(
        TEST_SCREENS,
        TEST_RMS_RAD,
        stream_seed(ctx.seed, "characterization screens"),
    );
    let in_modes = compare_on_screens(&fitted, bench, &screens)?;
    let higher_order = HIGHER_ORDER_RMS_RAD
        .iter()
        .map(|&rms| compare_on_screens(&fitted, bench, &screens.with_higher_order(rms, HIGHER_ORDER_LAST_NOLL)))
        .collect::<Result<Vec<_>, _>>()?;
    Ok(BenchFit {
        bench: bench_name,
        basis,
        elements,
        fit,
        fitted,
        seconds,
        in_modes,
        higher_order,
    })
}

pub fn run(ctx: &Context) -> Result<Section, CliError> {
    let dir = ctx.file("characterization");
    std::fs::create_dir_all(&dir).map_err(|e| CliError::io(&dir, e))?;
    let ideal = build_ideal(Injection::default(), MODES, ctx.seed)?.model;
    let bpm = build_from_basis_file(Injection::default(), MODES, &ctx.file("bpm_basis.npz"))?.model;
    let mut fits = Vec::new();
    for (bench, name) in [(&bpm, "BPM"), (&ideal, "ideal")] {
        for basis in [BasisChoice::Entrance, BasisChoice::Model] {
            fits.push(fit_bench(ctx, &ideal, bench, name, basis)?);
        }
    }
    let default = &fits[0];
    write_fit(&dir.join("A.npy"), &default.fit)?;
    save_model(&default.fitted, &dir.join("fitted_lantern.npz"))?;
    let ports = ctx.calib_study_ports;
    let rows = study(&dir, ports, 1, ctx.seed)?;
    let mut table = String::from(
        "| bench | basis | K | in the probed modes: median / worst | + 0.1 rad to Noll 100 | + 0.3 rad to Noll 100 | Jacobian at flat | fit (s) |\n\
         |---|---|---|---|---|---|---|---|\n",
    );
    for f in &fits {
        table += &format!(
            "| {} | {} | {} | {:.2e} / {:.2e} | {:.2e} / {:.2e} | {:.2e} / {:.2e} | {:.2e} | {:.2} |\n",
            f.bench,
            f.basis.name(),
            f.elements,
            f.in_modes.intensity_median,
            f.in_modes.intensity_max,
            f.higher_order[0].intensity_median,
            f.higher_order[0].intensity_max,
            f.higher_order[1].intensity_median,
            f.higher_order[1].intensity_max,
            f.in_modes.jacobian_at_flat,
            f.seconds,
        );
    }
    let n = ideal.n_ports();
    let markdown = format!(
        "The plan is made on the ideal lantern's optics (Noll 2..19), the bench is the BPM stage's lantern: \
         {} probes of RMS uniform in [0, {STROKE_RAD}] rad (the model basis: its {n} SVD screens and flat, then queries of \
         {STROKE_RAD} rad RMS), {READ_NOISE} read noise, `lifted` start + maximum-likelihood refinement. The entrance basis \
         holds the entrance's {} guided LP modes and {DEFAULT_EXTRA_ELEMENTS} principal components of the probes' focal \
         fields beyond them; the model basis is the paper's. Prediction error: the relative difference of the port \
         intensities `||I_fit - I_bench|| / ||I_bench||` on {TEST_SCREENS} new screens of RMS uniform in \
         [{}, {}] rad over Noll 2..19, then the same screens with higher-order content (an isotropic random direction \
         over Noll 20..{HIGHER_ORDER_LAST_NOLL} of the RMS given), median / worst.\n\n{table}\n\
         The default fit's relative uncertainty of A: {:.2e}.\n\n\
         Solver study (random {ports}-port problems, one trial; `lantern calib study` for more):\n\n{}\n\
         {figures}Files: `characterization/A.npy`, `A_sigma.npy`, `A_covariance.npy`, `A.json` (the BPM bench, entrance basis), \
         `fitted_lantern.npz`, `study.csv`, `study_noise.png`, `study_probes.png`.\n",
        2 * n * n,
        default.elements - DEFAULT_EXTRA_ELEMENTS,
        TEST_RMS_RAD.0,
        TEST_RMS_RAD.1,
        relative_uncertainty(&default.fit),
        study_table(&rows),
        figures = [
            figure(
                "error against read noise",
                "characterization/study_noise.png",
                "The fitted matrix's error against the read noise, each solver with and without refinement; the paper publishes no error figure for its solver (`paper`).",
            ),
            figure(
                "error against probes",
                "characterization/study_probes.png",
                "The same error against the number of probes at 1 % read noise: more probes average the noise down.",
            ),
        ]
        .concat(),
    );
    let summary_of = |f: &BenchFit| {
        json!({
            "bench": f.bench,
            "basis": f.basis.name(),
            "elements": f.elements,
            "intensity_median": f.in_modes.intensity_median,
            "intensity_max": f.in_modes.intensity_max,
            "jacobian_at_flat": f.in_modes.jacobian_at_flat,
            "higher_order": HIGHER_ORDER_RMS_RAD.iter().zip(&f.higher_order).map(|(rms, c)| json!({
                "rms_rad": rms, "last_noll": HIGHER_ORDER_LAST_NOLL,
                "intensity_median": c.intensity_median, "intensity_max": c.intensity_max,
            })).collect::<Vec<_>>(),
            "fit_seconds": f.seconds,
        })
    };
    Ok(Section {
        title: "Characterization".into(),
        markdown,
        summary: json!({
            "probes": 2 * n * n,
            "read_noise": READ_NOISE,
            "test_screens": TEST_SCREENS,
            "fits": fits.iter().map(summary_of).collect::<Vec<_>>(),
            "relative_uncertainty_of_A": relative_uncertainty(&default.fit),
        }),
    })
}
