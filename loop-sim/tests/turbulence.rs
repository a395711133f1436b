//! The infinite phase screen against von Karman theory (Assemat, Wilson & Gendron 2006).

use lantern_loop::LoopError;
use lantern_loop::turbulence::{InfinitePhaseScreen, ScreenSpec};

/// The paper's system: D = 10 m on 120 px, L0 = 50 m, 10 m/s, here D/r0 = 16.
fn paper_spec(velocity_m_per_s: [f64; 2]) -> ScreenSpec {
    ScreenSpec {
        pixels: 120,
        pixel_m: 10.0 / 120.0,
        r0_m: 10.0 / 16.0,
        outer_scale_m: 50.0,
        velocity_m_per_s,
    }
}

/// Sums of squared phase differences at separations `seps` (px), along x and along y.
struct StructureEstimate {
    seps: Vec<usize>,
    sum_x: Vec<f64>,
    sum_y: Vec<f64>,
    count_x: Vec<f64>,
    count_y: Vec<f64>,
}

impl StructureEstimate {
    fn new(seps: &[usize]) -> Self {
        let k = seps.len();
        Self {
            seps: seps.to_vec(),
            sum_x: vec![0.0; k],
            sum_y: vec![0.0; k],
            count_x: vec![0.0; k],
            count_y: vec![0.0; k],
        }
    }

    fn add(&mut self, phase: &[f64], n: usize) {
        for (k, &r) in self.seps.iter().enumerate() {
            for row in phase.chunks_exact(n) {
                self.sum_x[k] += row.iter().zip(&row[r..]).map(|(a, b)| (b - a).powi(2)).sum::<f64>();
            }
            for (row, shifted) in phase.chunks_exact(n).zip(phase[r * n..].chunks_exact(n)) {
                self.sum_y[k] += row.iter().zip(shifted).map(|(a, b)| (b - a).powi(2)).sum::<f64>();
            }
            self.count_x[k] += (n * (n - r)) as f64;
            self.count_y[k] += (n * (n - r)) as f64;
        }
    }

    /// Ratios measured / theory along x and along y.
    fn ratios(&self, spec: &ScreenSpec) -> Vec<(usize, f64, f64)> {
        let vk = spec.statistics();
        self.seps
            .iter()
            .enumerate()
            .map(|(k, &r)| {
                let theory = vk.structure_function(r as f64 * spec.pixel_m);
                (
                    r,
                    self.sum_x[k] / self.count_x[k] / theory,
                    self.sum_y[k] / self.count_y[k] / theory,
                )
            })
            .collect()
    }
}

/// Flows `realisations` screens by `pupils` pupil widths, the larger velocity component moving one
/// pixel per step, and estimates the structure function on the screen after every half pupil of
/// flow (from the first pupil on, all of its pixels come from the extrusion).
fn flowed_structure(spec: &ScreenSpec, seeds: std::ops::Range<u64>, pupils: usize) -> Vec<(usize, f64, f64)> {
    let n = spec.pixels;
    let mut seps = vec![1, 2, 4, 8, 16, 32, n / 2];
    seps.dedup();
    let mut estimate = StructureEstimate::new(&seps);
    let dt = spec.pixel_m / spec.velocity_m_per_s[0].abs().max(spec.velocity_m_per_s[1].abs());
    let mut screen = InfinitePhaseScreen::new(spec, 0).unwrap();
    let mut phase = vec![0.0; n * n];
    for seed in seeds {
        screen.reseed(seed);
        for _ in 0..2 * pupils {
            for _ in 0..n / 2 {
                screen.advance(dt).unwrap();
            }
            screen.phase_into(&mut phase);
            estimate.add(&phase, n);
        }
    }
    estimate.ratios(spec)
}

fn assert_ratios(label: &str, ratios: &[(usize, f64, f64)], tolerance: f64) {
    for &(r, rx, ry) in ratios {
        eprintln!("{label}: r = {r:3} px  D/D_vK along x {rx:.4}, along y {ry:.4}");
    }
    for &(r, rx, ry) in ratios {
        assert!(
            (rx - 1.0).abs() < tolerance,
            "{label}: D({r} px) along x / von Karman = {rx}"
        );
        assert!(
            (ry - 1.0).abs() < tolerance,
            "{label}: D({r} px) along y / von Karman = {ry}"
        );
    }
}

#[test]
fn initial_screens_have_the_von_karman_structure_function() {
    // 32 px across 10 m, L0 = 20 m: 1000 independent exact draws.
    let spec = ScreenSpec {
        pixels: 32,
        pixel_m: 10.0 / 32.0,
        r0_m: 10.0 / 16.0,
        outer_scale_m: 20.0,
        velocity_m_per_s: [10.0, 0.0],
    };
    let mut estimate = StructureEstimate::new(&[1, 2, 4, 8, 16]);
    let mut screen = InfinitePhaseScreen::new(&spec, 0).unwrap();
    for seed in 0..1000 {
        screen.reseed(seed);
        estimate.add(&screen.phase(), 32);
    }
    assert_ratios("initial", &estimate.ratios(&spec), 0.10);
}

#[test]
fn flowed_screens_keep_the_von_karman_structure_function_for_an_x_wind() {
    // The paper's system flowed by 4 x 240 pupils (9.6 km of screen). The spread of the ratio at
    // n/2 across the wind is about 3 % here (the screen decorrelates only over L0 = 5 pupils).
    let ratios = flowed_structure(&paper_spec([10.0, 0.0]), 1000..1004, 240);
    assert_ratios("flowed x", &ratios, 0.10);
}

#[test]
fn flowed_screens_keep_the_von_karman_structure_function_for_a_diagonal_wind() {
    // Every step adds a column on the left and a row at the bottom; 64 px across 10 m, L0 = 50 m,
    // flowed by 2 x 700 pupils.
    let spec = ScreenSpec {
        pixels: 64,
        pixel_m: 10.0 / 64.0,
        velocity_m_per_s: [-7.0, -7.0],
        ..paper_spec([0.0; 2])
    };
    let ratios = flowed_structure(&spec, 1000..1002, 700);
    assert_ratios("flowed diagonal", &ratios, 0.10);
}

/// The extrusion's systematic error, with many more pupils than the tests above: every ratio to
/// von Karman within 3 % (measured 0.993 .. 1.013 over the 21 ratios, 504 s on 2 cores).
#[test]
#[ignore]
fn flowed_structure_function_with_high_statistics() {
    let many = 1000..1016;
    assert_ratios(
        "flowed x, 16 x 500 pupils",
        &flowed_structure(&paper_spec([10.0, 0.0]), many.clone(), 500),
        0.03,
    );
    assert_ratios(
        "flowed y, 16 x 500 pupils",
        &flowed_structure(&paper_spec([0.0, -10.0]), many.clone(), 500),
        0.03,
    );
    assert_ratios(
        "flowed diagonal, 16 x 500 pupils",
        &flowed_structure(&paper_spec([-7.0, -7.0]), many, 500),
        0.03,
    );
}

#[test]
fn same_seed_same_screen_other_seed_other_screen() {
    let spec = ScreenSpec {
        pixels: 40,
        pixel_m: 0.125,
        outer_scale_m: 20.0,
        ..paper_spec([3.0, -8.0])
    };
    let mut a = InfinitePhaseScreen::new(&spec, 7).unwrap();
    let mut b = InfinitePhaseScreen::new(&spec, 7).unwrap();
    let mut c = InfinitePhaseScreen::new(&spec, 8).unwrap();
    for _ in 0..200 {
        for s in [&mut a, &mut b, &mut c] {
            s.advance(1.0 / 800.0).unwrap();
        }
    }
    let (pa, pb, pc) = (a.phase(), b.phase(), c.phase());
    assert_eq!(pa, pb);
    let rms = (pa.iter().map(|v| v * v).sum::<f64>() / pa.len() as f64).sqrt();
    let diff = (pa.iter().zip(&pc).map(|(x, y)| (x - y).powi(2)).sum::<f64>() / pa.len() as f64).sqrt();
    assert!(diff > 0.1 * rms, "seeds 7 and 8 differ by {diff} rad rms");
    // Reseeding reproduces a fresh construction, flow included.
    c.reseed(7);
    for _ in 0..200 {
        c.advance(1.0 / 800.0).unwrap();
    }
    assert_eq!(c.phase(), pa);
    assert!((a.shift_m()[0] - 0.75).abs() < 1e-12 && (a.shift_m()[1] + 2.0).abs() < 1e-12);
}

/// Maximum of |new[y][x] - old[y - dy][x - dx]| over the pixels present in both.
fn max_shift_error(old: &[f64], new: &[f64], n: usize, dx: i64, dy: i64) -> f64 {
    let mut worst: f64 = 0.0;
    for y in 0..n as i64 {
        for x in 0..n as i64 {
            let (sx, sy) = (x - dx, y - dy);
            if (0..n as i64).contains(&sx) && (0..n as i64).contains(&sy) {
                worst = worst.max((new[(y * n as i64 + x) as usize] - old[(sy * n as i64 + sx) as usize]).abs());
            }
        }
    }
    worst
}

#[test]
fn one_pixel_of_flow_shifts_the_phase_by_one_pixel() {
    let n = 32;
    for (velocity, dx, dy) in [
        ([10.0, 0.0], 1, 0),
        ([-10.0, 0.0], -1, 0),
        ([0.0, 10.0], 0, 1),
        ([0.0, -10.0], 0, -1),
        ([10.0, -10.0], 1, -1),
    ] {
        let spec = ScreenSpec {
            pixels: n,
            pixel_m: 0.125,
            r0_m: 0.2,
            outer_scale_m: 20.0,
            velocity_m_per_s: velocity,
        };
        let mut screen = InfinitePhaseScreen::new(&spec, 3).unwrap();
        // Start from a sub-pixel position so the interpolation is exercised too.
        screen.advance(0.3 * 0.125 / 10.0).unwrap();
        let mut old = screen.phase();
        for step in 0..3 * n {
            screen.advance(0.125 / 10.0).unwrap();
            let new = screen.phase();
            let error = max_shift_error(&old, &new, n, dx, dy);
            assert!(
                error < 1e-9,
                "velocity {velocity:?}, step {step}: shifted pixels differ by {error}"
            );
            old = new;
        }
        let (shift, elapsed_s) = (screen.shift_m(), 0.00375 + (3 * n) as f64 * 0.0125);
        for axis in 0..2 {
            assert!((shift[axis] - velocity[axis] * elapsed_s).abs() < 1e-9, "{shift:?}");
        }
    }
}

#[test]
fn half_a_pixel_of_flow_averages_neighbours() {
    let n = 16;
    let spec = ScreenSpec {
        pixels: n,
        pixel_m: 0.1,
        r0_m: 0.1,
        outer_scale_m: 10.0,
        velocity_m_per_s: [2.0, 0.0],
    };
    let mut screen = InfinitePhaseScreen::new(&spec, 11).unwrap();
    let old = screen.phase();
    screen.advance(0.025).unwrap();
    let half = screen.phase();
    for y in 0..n {
        for x in 1..n {
            let expected = 0.5 * (old[y * n + x - 1] + old[y * n + x]);
            assert!((half[y * n + x] - expected).abs() < 1e-12);
        }
    }
    // Two half steps equal one whole step: the stored pixels are kept.
    screen.advance(0.025).unwrap();
    assert!(max_shift_error(&old, &screen.phase(), n, 1, 0) < 1e-12);
}

#[test]
fn bad_specs_are_refused() {
    let good = paper_spec([10.0, 0.0]);
    let cases: Vec<(ScreenSpec, &str)> = vec![
        (
            ScreenSpec {
                r0_m: -0.1,
                ..good.clone()
            },
            "r0_m",
        ),
        (
            ScreenSpec {
                pixels: 0,
                ..good.clone()
            },
            "pixels",
        ),
        (
            ScreenSpec {
                pixels: 3,
                ..good.clone()
            },
            "pixels",
        ),
        (
            ScreenSpec {
                pixel_m: 0.0,
                ..good.clone()
            },
            "pixel_m",
        ),
        (
            ScreenSpec {
                outer_scale_m: f64::INFINITY,
                ..good.clone()
            },
            "outer_scale_m",
        ),
        (
            ScreenSpec {
                velocity_m_per_s: [10.0, f64::NAN],
                ..good.clone()
            },
            "velocity_m_per_s[1]",
        ),
    ];
    for (spec, field) in cases {
        match InfinitePhaseScreen::new(&spec, 0) {
            Err(LoopError::Parameter { what, .. }) => assert_eq!(what, field),
            other => panic!("{spec:?} gave {other:?}"),
        }
    }
    let cheap = ScreenSpec {
        pixels: 8,
        outer_scale_m: 5.0,
        ..good
    };
    let mut screen = InfinitePhaseScreen::new(&cheap, 0).unwrap();
    assert!(matches!(screen.advance(f64::NAN), Err(LoopError::Parameter { .. })));
}

#[test]
fn spec_reads_from_toml() {
    let spec: ScreenSpec = toml::from_str(
        "pixels = 120\npixel_m = 0.083333\nr0_m = 0.625\nouter_scale_m = 50.0\nvelocity_m_per_s = [10.0, 0.0]\n",
    )
    .unwrap();
    assert_eq!(spec.pixels, 120);
    assert_eq!(spec.velocity_m_per_s, [10.0, 0.0]);
    assert!(
        toml::from_str::<ScreenSpec>(
            "pixels = 120\npixel_m = 0.1\nr0_m = 0.6\nouter_scale_m = 50.0\nvelocity_m_per_s = [1.0, 0.0]\nwind = 3\n"
        )
        .is_err()
    );
}

/// Per-frame cost on the paper's system: `advance(1/800) + phase_into`, median of many frames,
/// alone and with a small faer product between frames (as in a loop); every timed frame is
/// checked to be finite and to have moved (no timing limit: the figures are printed).
/// `cargo test --release -p lantern-loop --test turbulence -- --ignored --nocapture frame_cost`
#[test]
#[ignore]
fn frame_cost_on_the_paper_system() {
    let spec = paper_spec([10.0, 0.0]);
    let start = std::time::Instant::now();
    let mut screen = InfinitePhaseScreen::new(&spec, 1).unwrap();
    eprintln!(
        "construction: {:.1} ms ({screen:?})",
        start.elapsed().as_secs_f64() * 1e3
    );
    let start = std::time::Instant::now();
    screen.reseed(2);
    eprintln!("reseed: {:.1} ms", start.elapsed().as_secs_f64() * 1e3);
    let mut lines: Vec<f64> = (0..2000)
        .map(|_| {
            let t = std::time::Instant::now();
            screen.advance(spec.pixel_m / 10.0).unwrap();
            t.elapsed().as_secs_f64()
        })
        .collect();
    lines.sort_by(f64::total_cmp);
    eprintln!(
        "advance by one pixel (one new column): median {:.1} us",
        lines[1000] * 1e6
    );
    let mut phase = vec![0.0; 120 * 120];
    let a = faer::Mat::<f64>::from_fn(64, 64, |i, j| (i + 2 * j) as f64);
    for with_faer in [false, true] {
        let mut times = Vec::with_capacity(8000);
        let mut previous = phase.clone();
        for _ in 0..8000 {
            if with_faer {
                std::hint::black_box(&a * &a);
            }
            let t = std::time::Instant::now();
            screen.advance(1.0 / 800.0).unwrap();
            screen.phase_into(&mut phase);
            times.push(t.elapsed().as_secs_f64());
            // What is timed is a screen that flows: every frame finite and moved on.
            assert!(phase.iter().all(|v| v.is_finite()), "a non-finite phase");
            assert!(phase != previous, "the screen did not move in 1/800 s at 10 m/s");
            previous.copy_from_slice(&phase);
        }
        let mut phase_only: Vec<f64> = (0..2000)
            .map(|_| {
                let t = std::time::Instant::now();
                screen.phase_into(&mut phase);
                t.elapsed().as_secs_f64()
            })
            .collect();
        phase_only.sort_by(f64::total_cmp);
        eprintln!("phase_into alone: median {:.1} us", phase_only[1000] * 1e6);
        times.sort_by(f64::total_cmp);
        let mean = times.iter().sum::<f64>() / times.len() as f64;
        eprintln!(
            "advance(1/800) + phase_into, 120 px{}: median {:.1} us, mean {:.1} us, 99th percentile {:.1} us",
            if with_faer {
                ", a faer product between frames"
            } else {
                ""
            },
            times[times.len() / 2] * 1e6,
            mean * 1e6,
            times[times.len() * 99 / 100] * 1e6
        );
    }
}
