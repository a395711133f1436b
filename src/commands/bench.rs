//! `lantern bench`: medians of the hot paths on one core, each with a baseline timed in the same
//! run, so that a ratio survives a noisy shared machine.

use std::hint::black_box;
use std::time::Instant;

use clap::Args;
use lantern_loop::Latency;
use lantern_model::Injection;

use crate::cli_error::CliError;
use crate::commands::model::build_ideal;
use crate::commands::nn::load_network;
use crate::commands::recon::{GsAccelerationArg, GsArgs};
use lantern_calib::characterization::synthetic::SyntheticProblem;
use lantern_calib::network_training::initial_network;
use lantern_calib::{
    LinearReconstructor, Method, ProbeSet, Regularisation, SolveOptions, TrainingSettings, characterize,
};
use lantern_model::Reconstructor;
use lantern_model::bpm::{BpmSettings, Field, Propagator, Reference, StepPoint};
use lantern_model::gerchberg_saxton::GerchbergSaxton;
use lantern_model::gradient_retrieval::{GradientRetrieval, GradientSettings};
use lantern_model::lantern_geometry::LanternGeometry;
use lantern_model::transpose::transpose_block;

#[derive(Args)]
pub struct BenchArgs {
    /// Timing samples per path (the median is reported).
    #[arg(long, default_value_t = 31)]
    samples: usize,
    /// Pupil pixels across the diameter.
    #[arg(long, default_value_t = 60)]
    pupil_pixels: usize,
    /// Number of sensed modes.
    #[arg(long, default_value_t = 9)]
    modes: usize,
    /// Trained network weights to time, and to warm-start the gradient solver from (default: the
    /// paper's architecture with initial weights, and the gradient solver from the linear estimate).
    #[arg(long)]
    net: Option<std::path::PathBuf>,
    #[command(flatten)]
    gs: GsArgs,
}

/// Median time per call in microseconds: each sample times enough calls to last about 2 ms.
fn median_us(samples: usize, mut f: impl FnMut()) -> f64 {
    let start = Instant::now();
    f();
    let once = start.elapsed().as_secs_f64().max(1e-7);
    let calls = ((2e-3 / once).ceil() as usize).clamp(1, 100_000);
    let mut times: Vec<f64> = (0..samples.max(1))
        .map(|_| {
            let t = Instant::now();
            for _ in 0..calls {
                f();
            }
            t.elapsed().as_secs_f64() * 1e6 / calls as f64
        })
        .collect();
    times.sort_by(f64::total_cmp);
    times[times.len() / 2]
}

/// Per-frame latency of a reconstructor, as the loop's real-time path sees it.
struct FrameLatency {
    name: &'static str,
    latency: Latency,
}

/// Each of the frames (`n` ports each) reconstructed alone by `f`, `rounds` times over, each
/// call timed on its own.
fn frame_latency(name: &'static str, frames: &[f64], n: usize, rounds: usize, f: impl Fn(&[f64])) -> FrameLatency {
    let times: Vec<f64> = (0..rounds.max(1))
        .flat_map(|_| frames.chunks_exact(n))
        .map(|frame| {
            let t = Instant::now();
            f(black_box(frame));
            t.elapsed().as_secs_f64()
        })
        .collect();
    FrameLatency {
        name,
        latency: Latency::of_seconds(&times).expect("the bench has test frames"),
    }
}

/// Median microseconds of one beam-propagation step through the middle of the paper's taper on
/// the paper's grid, and of copying the field's two planes (the memory traffic of one pass).
fn bpm_step_us(samples: usize) -> Result<(f64, f64), CliError> {
    let geometry = LanternGeometry::from_toml(include_str!("../../examples/paper-19port.toml"), "paper-19port.toml")?;
    let settings = BpmSettings::default();
    let mut propagator = Propagator::new(&settings, geometry.wavelength_um, geometry.cladding_index)?;
    let grid = propagator.grid().clone();
    let mut index_squared = vec![0.0; grid.len()];
    geometry.index_squared(&grid, 0.5 * geometry.length_um, &mut index_squared);
    let beam: Vec<lantern_model::C64> =
        grid.evaluate(|x, y| lantern_model::C64::new((-(x * x + y * y) / 400.0).exp(), 0.0));
    let mut field = Field::from_complex(grid.nx, &beam);
    let samples = samples.min(15);
    // Ten steps a sample through the fixed profile, per step.
    let reference = Reference {
        n0: geometry.cladding_index,
        pitch_um: settings.dx_um,
    };
    let mut index_at = |_: StepPoint, out: &mut [f64]| {
        out.copy_from_slice(&index_squared);
        reference
    };
    let step = 0.1
        * median_us(samples, || {
            propagator.propagate(black_box(&mut field), &[settings.dz_um; 10], &mut index_at, &mut |_| {})
        });
    let mut copy = field.clone();
    let copy_us = median_us(samples, || {
        copy.re.copy_from_slice(black_box(&field.re));
        copy.im.copy_from_slice(black_box(&field.im));
    });
    Ok((step, copy_us))
}

/// Median microseconds of transposing one plane of the paper's BPM grid, and of copying it.
fn transpose_us(samples: usize) -> (f64, f64) {
    let n = 512;
    let src: Vec<f64> = (0..n * n).map(|i| i as f64).collect();
    let mut dst = vec![0.0; n * n];
    let transpose = median_us(samples, || transpose_block(black_box(&src), n, &mut dst, n, n, n));
    let copy = median_us(samples, || dst.copy_from_slice(black_box(&src)));
    (transpose, copy)
}

struct Row {
    path: String,
    ours: f64,
    baseline_name: &'static str,
    baseline: f64,
}

pub fn run(args: &BenchArgs) -> Result<(), CliError> {
    let injection = Injection {
        pupil_pixels: args.pupil_pixels,
        ..Injection::default()
    };
    let built = build_ideal(injection, args.modes, 1)?;
    let (model, optics) = (&built.model, &built.optics);
    let linear = LinearReconstructor::calibrate(model, 0.01, Regularisation::Cutoff { fraction: 1e-3 })?;
    let gs = args.gs.solver(model, &linear)?;
    let plain = GsArgs {
        gs_acceleration: GsAccelerationArg::None,
        ..args.gs
    };
    let gs_plain = plain.solver(model, &linear)?;
    let network = match &args.net {
        Some(path) => load_network(path, model)?,
        None => {
            let widths: Vec<usize> = [model.n_ports()]
                .into_iter()
                .chain(TrainingSettings::default().hidden)
                .chain([model.n_modes()])
                .collect();
            initial_network(&widths, 1)?
        }
    };
    // The gradient solver starts from the trained network when one is given, as `lantern recon`.
    let (warm_start, warm_start_name): (&dyn Reconstructor, &str) = match &args.net {
        Some(_) => (&network, "the network"),
        None => (&linear, "linear"),
    };
    let phase_retrieval = GradientRetrieval::new(model, GradientSettings::default(), Some(warm_start));
    // Frames of the paper's test distribution.
    let frames = model.intensities_batch(&lantern_calib::paper_draw(64, args.modes, 1.0, 7)?);
    let (n, m) = (model.n_ports(), model.n_modes());
    let frames_count = frames.len() / n;
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .map_err(|e| CliError::Usage(e.to_string()))?;
    let c: Vec<f64> = (0..m).map(|i| 0.3 * ((i as f64 + 1.0) * 1.7).sin()).collect();
    // Characterization of a random 19-port problem, Q = N^2 probes, 0.1 % read noise.
    let problem = SyntheticProblem::draw(19, 19 * 19, 1e-3, 1);
    let probes = ProbeSet::new("bench", 19, 19, problem.fields, problem.intensities)?;
    let rows = pool.install(|| {
        let solve = |method, refine| {
            median_us(args.samples.min(9), || {
                black_box(characterize("bench", &probes, SolveOptions {
                        method,
                        refine,
                        ..SolveOptions::default()
                    }).ok());
            })
        };
        let characterization = solve(Method::Lifted, true);
        let paper_solver = solve(Method::Paper, false);
        let mut ws = model.workspace();
        let mut y = vec![0.0; n];
        let mut j = vec![0.0; n * m];
        let intensities = median_us(args.samples, || model.intensities_into(black_box(&c), &mut y, &mut ws));
        let chain = median_us(args.samples, || {
            black_box(optics.intensities(black_box(&c)));
        });
        let jacobian = median_us(args.samples, || {
            model.jacobian_into(black_box(&c), &mut y, &mut j, &mut ws)
        });
        // Baseline: the central-difference Jacobian through the same fast intensities.
        let mut plus = c.clone();
        let mut yp = vec![0.0; n];
        let mut ym = vec![0.0; n];
        let finite_difference = median_us(args.samples, || {
            for k in 0..m {
                plus[k] += 1e-6;
                model.intensities_into(&plus, &mut yp, &mut ws);
                plus[k] -= 2e-6;
                model.intensities_into(&plus, &mut ym, &mut ws);
                plus[k] += 1e-6;
                for i in 0..n {
                    j[i * m + k] = (yp[i] - ym[i]) / 2e-6;
                }
            }
            black_box(&j);
        });
        let weights = vec![1.0; n];
        let measured = y.clone();
        let gradient = median_us(args.samples, || {
            black_box(model.misfit_gradient(black_box(&c), &measured, &weights, &mut ws));
        });
        // Baseline: the misfit's gradient by central differences.
        let misfit = |c: &[f64], ws: &mut lantern_model::Workspace, y: &mut [f64]| -> f64 {
            model.intensities_into(c, y, ws);
            y.iter().zip(&measured).map(|(a, b)| 0.5 * (a - b) * (a - b)).sum()
        };
        let mut g = vec![0.0; m];
        let gradient_fd = median_us(args.samples, || {
            for k in 0..m {
                plus[k] += 1e-6;
                let up = misfit(&plus, &mut ws, &mut yp);
                plus[k] -= 2e-6;
                let down = misfit(&plus, &mut ws, &mut ym);
                plus[k] += 1e-6;
                g[k] = (up - down) / 2e-6;
            }
            black_box(&g);
        });
        let n_frames = frames.len() / n;
        let mut frame = 0;
        let mut next = || {
            frame = (frame + 1) % n_frames;
            &frames[frame * n..(frame + 1) * n]
        };
        let linear_us = median_us(args.samples, || {
            black_box(linear.reconstruct_checked(black_box(next())));
        });
        let gradient_us = median_us(args.samples, || {
            black_box(phase_retrieval.reconstruct_checked(black_box(next())));
        });
        let nn_us = median_us(args.samples, || {
            black_box(network.reconstruct_checked(black_box(next())));
        });
        let gs_us = median_us(args.samples, || {
            black_box(gs.reconstruct_checked(black_box(next())));
        });
        let gs_plain_us = median_us(args.samples, || {
            black_box(gs_plain.reconstruct_checked(black_box(next())));
        });
        let mean_iterations = |solver: &GerchbergSaxton| {
            frames
                .chunks_exact(n)
                .map(|frame| solver.solve(frame).iterations as f64)
                .sum::<f64>()
                / n_frames as f64
        };
        let (gs_iterations, gs_plain_iterations) = (mean_iterations(&gs), mean_iterations(&gs_plain));
        let latency = |name, solver: &dyn Reconstructor| {
            frame_latency(name, &frames, n, args.samples, |frame| {
                black_box(solver.reconstruct_checked(frame));
            })
        };
        let latencies = vec![
            latency("linear", &linear),
            latency("neural network", &network),
            latency("Gerchberg-Saxton", &gs),
            latency("gradient", &phase_retrieval),
        ];
        let (bpm_step, bpm_copy) = bpm_step_us(args.samples)?;
        let (transpose, plane_copy) = transpose_us(args.samples);
        let rows = vec![
            Row {
                path: "characterization solve, N = 19, Q = N^2 (lifted + refinement)".into(),
                ours: characterization,
                baseline_name: "the paper's solver alone",
                baseline: paper_solver,
            },
            Row {
                path: format!(
                    "Gerchberg-Saxton reconstruction (Anderson, mean {gs_iterations:.1} iterations over {n_frames} frames)"
                ),
                ours: gs_us,
                baseline_name: "the paper's plain iterations",
                baseline: gs_plain_us,
            },
            Row {
                path: format!("Gerchberg-Saxton iteration (plain, mean {gs_plain_iterations:.1} a frame)"),
                ours: gs_plain_us / gs_plain_iterations,
                baseline_name: "one intensities evaluation",
                baseline: intensities,
            },
            Row {
                path: "linear reconstruction".into(),
                ours: linear_us,
                baseline_name: "one intensities evaluation",
                baseline: intensities,
            },
            Row {
                path: "neural-network reconstruction".into(),
                ours: nn_us,
                baseline_name: "one intensities evaluation",
                baseline: intensities,
            },
            Row {
                path: format!("gradient reconstruction from {warm_start_name} (mean over 64 test frames)"),
                ours: gradient_us,
                baseline_name: "one intensities evaluation",
                baseline: intensities,
            },
            Row {
                path: "intensities".into(),
                ours: intensities,
                baseline_name: "uncollapsed chain (MFT + basis overlaps)",
                baseline: chain,
            },
            Row {
                path: "jacobian (exact)".into(),
                ours: jacobian,
                baseline_name: "central differences, 2M intensities",
                baseline: finite_difference,
            },
            Row {
                path: "misfit and its gradient".into(),
                ours: gradient,
                baseline_name: "central differences, 2M misfits",
                baseline: gradient_fd,
            },
            Row {
                path: "transpose of a 512 x 512 f64 plane (AVX2 4 x 4 tiles)".into(),
                ours: transpose,
                baseline_name: "a copy of the plane",
                baseline: plane_copy,
            },
            Row {
                path: "BPM z-step, the paper's lantern and grid (512 x 512 at 1 um, dz = 50 um)".into(),
                ours: bpm_step,
                baseline_name: "a copy of the field's two planes",
                baseline: bpm_copy,
            },
        ];
        Ok::<_, CliError>((rows, latencies))
    })?;
    let (rows, latencies) = rows;
    println!(
        "{}; kernels at {} (LANTERN_SIMD narrows them; faer's products choose their own)",
        crate::machine::cpu_description(),
        lantern_model::simd::simd_level().name()
    );
    println!(
        "N = {n}, M = {m}, P = {} ({} active pixels), one thread, median of {} samples",
        model.pupil_pixels(),
        model.active_pixels(),
        args.samples
    );
    println!("| path | per frame (us) | baseline | baseline (us) | baseline / ours |");
    println!("|---|---|---|---|---|");
    for r in rows {
        let ratio = r.baseline / r.ours;
        let ratio = if ratio < 1.0 {
            format!("{ratio:.3}")
        } else {
            format!("{ratio:.1}")
        };
        println!(
            "| {} | {:.2} | {} | {:.2} | {ratio} |",
            r.path, r.ours, r.baseline_name, r.baseline
        );
    }
    println!();
    println!(
        "Per-frame latency: each of the {} test frames reconstructed alone, {} times over, one thread; the 800 Hz frame is 1250 us",
        frames_count,
        args.samples.max(1)
    );
    println!("| reconstructor | median (us) | 95th percentile (us) | max (us) | median / 95th within the frame |");
    println!("|---|---|---|---|---|");
    let fits = |us: f64| if us <= 1250.0 { "yes" } else { "no" };
    for FrameLatency { name, latency: l } in latencies {
        println!(
            "| {name} | {:.1} | {:.1} | {:.1} | {} / {} |",
            l.median_us,
            l.p95_us,
            l.max_us,
            fits(l.median_us),
            fits(l.p95_us)
        );
    }
    Ok(())
}
