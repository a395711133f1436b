//! Stage 5: the closed loop (the paper's section 5) on its AO system: the pyramid alone and the
//! pyramid with the beam-propagated lantern (the paper's is lightbeam's) and each reconstructor,
//! for each D/r0, the same turbulence for every configuration. The BPM lantern makes the ports;
//! the reconstructors read them with the model that characterization (stage 4) fitted to it, its
//! first 9 modes, not with the BPM model itself; the network was trained on the BPM lantern's
//! frames (stage 3), as one would record them on the bench.

use lantern_calib::NeuralReconstructor;
use lantern_loop::{GradientStart, Scenario};
use lantern_model::model_file::{load_model, save_model};
use serde_json::json;

use super::{Context, Section, figure};
use crate::cli_error::CliError;
use crate::commands::closed_loop::{CONFIGURATIONS, LoopNetworks, study, write_study};
use crate::commands::loop_matrix;

pub fn run(ctx: &Context) -> Result<Section, CliError> {
    let mut scenario = Scenario::default();
    scenario.control.frames = ctx.loop_frames;
    scenario.turbulence.d_over_r0 = ctx.loop_dr0.clone();
    scenario.validate()?;
    scenario.lantern.truth_model = Some(ctx.file("bpm_lantern_model.npz"));
    let fitted = load_model(&ctx.file("characterization/fitted_lantern.npz"))?;
    let model = fitted.with_first_modes(super::bpm_stage::SENSED_NOLLS.len())?;
    let dir = ctx.file("loop");
    // The model the stage's reconstructors read, for `lantern loop --model` on other scenarios.
    std::fs::create_dir_all(&dir).map_err(|e| CliError::io(&dir, e))?;
    save_model(&model, &dir.join("lantern_model.npz"))?;
    let network = NeuralReconstructor::load(&ctx.file("nn_BPM.npz"))?;
    let configs: Vec<String> = CONFIGURATIONS.iter().map(|c| c.to_string()).collect();
    let result = study(
        &scenario,
        model,
        LoopNetworks::single(Some(&network)),
        &configs,
        &[ctx.seed],
        &[scenario.lantern.photons],
        true,
    )?;
    let matrix = write_study(&dir, &scenario, &configs, &result)?;
    let mut table = format!(
        "| D/r0 at {:.0} nm | at {:.0} nm | {} | sensitivity |\n|---|---|{}---|\n",
        scenario.turbulence.r0_wavelength_m * 1e9,
        scenario.telescope.wavelength_m * 1e9,
        configs.join(" | "),
        "---|".repeat(configs.len())
    );
    let mut summary = serde_json::Map::new();
    for &d in &scenario.turbulence.d_over_r0 {
        let cells: Vec<String> = configs
            .iter()
            .map(|c| {
                let s = result.eventual(c, d).unwrap_or(f64::NAN);
                summary.insert(format!("D/r0={d}/{c}"), json!(s));
                format!("{s:.3}")
            })
            .collect();
        let sensing = scenario.turbulence.d_over_r0_at_sensing(&scenario.telescope, d)?;
        let sensitivity = matrix.sensitivity_at(d, None).unwrap_or(f64::NAN);
        summary.insert(format!("D/r0={d}/sensitivity"), json!(sensitivity));
        let sensitivity = if sensitivity >= 1e-3 {
            format!("{sensitivity:.3}")
        } else {
            format!("{sensitivity:.0e}")
        };
        table += &format!("| {d} | {sensing:.1} | {} | {sensitivity} |\n", cells.join(" | "));
    }
    let study_result = &result;
    let guards: Vec<String> = scenario
        .turbulence
        .d_over_r0
        .iter()
        .flat_map(|&d| {
            configs.iter().filter_map(move |c| {
                study_result
                    .guard_note(c, d)
                    .map(|note| format!("- {c} at D/r0 = {d}: {note}\n"))
            })
        })
        .collect();
    if !guards.is_empty() {
        table += &format!("\nGuards that acted:\n{}", guards.concat());
    }
    // The paper: every multi-WFS configuration above the pyramid alone up to moderate D/r0, below it
    // at the highest.
    let compared: Vec<_> = matrix.cells.iter().filter(|c| c.single.is_some()).collect();
    let held = compared
        .iter()
        .filter(|c| c.difference() >= -loop_matrix::LOSS_TOLERANCE)
        .count();
    let figures = [
        figure(
            "Strehl against time",
            "loop/strehl_vs_time.png",
            &format!(
                "Strehl against time for each configuration, the same turbulence in each, the lantern's loop closing at frame {}, as the paper's Strehl-over-time figure.",
                scenario.control.lantern_start_frame
            ),
        ),
        figure(
            "Eventual Strehl",
            "loop/eventual_strehl.png",
            &format!(
                "Eventual Strehl against D/r0. The paper finds every multi-WFS configuration above the pyramid alone up to moderate D/r0 and below it at the highest; here {held} of {} multi-WFS runs end at or above the pyramid alone (within {}).",
                compared.len(),
                loop_matrix::LOSS_TOLERANCE
            ),
        ),
    ]
    .concat();
    let ms = result.stage_ms();
    summary.insert("ms_per_frame".into(), json!(ms.total()));
    let markdown = format!(
        "The BPM stage's lantern makes the ports (as the paper's loop, a beam-propagated one); the reconstructors read them with \
         the model characterization fitted to it (its first 9 modes), so the loop is not tested on its own model's ports; {frames} frames at {rate} Hz per run; the lantern loop closes at frame {start}; a static {ncpa} rad focus NCPA \
         that only the lantern sees; gain {gain}, leak {leak}, f_cutoff {cutoff} Hz; D/r0 given at {r0_nm:.0} nm (the \
         paper's code: 500 nm); the lantern's reconstructors read {ports}; {reference}; the gradient solve starts each frame from {gradient_start}. Eventual Strehl at the lantern's \
         entrance (mean of the last 400 frames, or the last 40 % of shorter runs), and the loop's own sensitivity: how far the pyramid alone's \
         eventual Strehl moves when its DM's tip starts {tip:e} rad away from flat, which changes nothing physical: large where \
         the paper's 400-mode DM drifts at the pupil's rim behind its 30-pixel pyramid camera, so that the pyramid alone's Strehl \
         falls over the run (docs/closed-loop.md, \"The pyramid alone drifts\"). \
         One seed does not resolve differences between configurations of a few times that size:\n\n{table}\n\
         {figures}\
         Per frame (all runs, in parallel on every core): {:.2} ms, of which pyramid {:.2}, DM {:.2}, \
         reconstruction {:.2}, turbulence {:.2}, lantern {:.2}, Strehl {:.2}; the pyramid's interaction matrix \
         ({} modes, {} signals) took {:.1} s. Files: `loop/strehl.csv`, `loop/matrix.csv` (each configuration against the pyramid alone), `loop/summary.json`.\n",
        ms.total(),
        ms.pyramid,
        ms.dm,
        ms.reconstruction,
        ms.turbulence,
        ms.lantern,
        ms.strehl,
        scenario.dm.modes,
        result.signals,
        result.calibration_s,
        frames = scenario.control.frames,
        rate = scenario.control.loop_rate_hz,
        start = scenario.control.lantern_start_frame,
        ncpa = scenario.ncpa.rad.first().copied().unwrap_or(0.0),
        gain = scenario.control.gain,
        leak = scenario.control.leak,
        cutoff = scenario.control.cutoff_hz,
        r0_nm = scenario.turbulence.r0_wavelength_m * 1e9,
        ports = if scenario.lantern.normalise_flux {
            "its ports normalised to the model's unaberrated flux (a departure from the paper: docs/closed-loop.md)"
        } else {
            "its raw port intensities, as the paper"
        },
        tip = crate::commands::closed_loop::PERTURBATION_RAD,
        gradient_start = match scenario.lantern.gradient_start {
            GradientStart::Linear => "the linear reconstructor's reading",
            GradientStart::Network => "the network's reading",
        },
        reference = match scenario.control.pyramid_reference_frames {
            0 => "the pyramid has no reference for the NCPA correction, as the paper".to_string(),
            n => format!(
                "every {n} frames the pyramid is given a reference for the DM shape the lantern path holds \
                 (a departure from the paper: docs/closed-loop.md)"
            ),
        },
    );
    Ok(Section {
        title: "Closed loop".into(),
        markdown,
        summary: serde_json::Value::Object(summary),
    })
}
