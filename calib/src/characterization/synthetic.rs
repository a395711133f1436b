//! Random characterization problems for tests, the study and the benchmark: `A` `[N x K]` with
//! complex Gaussian entries `CN(0, 1)`; the `K` basis probes `e_k`, then queries `f = g + 2 e_0`
//! with `g ~ CN(0, I)` (a dominant flat component, as phase screens of moderate stroke give);
//! the bench's noise ([`crate::simulation::BenchNoise`]: Poisson counts, then Gaussian read noise
//! of a fraction of the mean intensity).

use lantern_model::C64;
use rand::SeedableRng;
use rand::rngs::StdRng;
use rand_distr::{Distribution, StandardNormal};

use crate::error::Result;
use crate::simulation::add_bench_noise;

/// Flat component of the queries, twice the RMS of each random coordinate.
pub const FLAT_AMPLITUDE: f64 = 2.0;

/// A drawn problem: the truth and its probes.
#[derive(Debug, Clone)]
pub struct SyntheticProblem {
    /// Ports `N`.
    pub ports: usize,
    /// Fitting-basis elements `K`.
    pub elements: usize,
    /// `A` `[N x K]`.
    pub truth: Vec<C64>,
    /// `[Q x K]`.
    pub fields: Vec<C64>,
    /// `[Q x N]`, with noise.
    pub intensities: Vec<f64>,
}

fn complex_gaussian(rng: &mut StdRng) -> C64 {
    let re: f64 = StandardNormal.sample(rng);
    let im: f64 = StandardNormal.sample(rng);
    C64::new(re, im) * std::f64::consts::FRAC_1_SQRT_2
}

impl SyntheticProblem {
    /// `n` ports and as many elements, `probes >= n` probes (the first `n` the basis probes),
    /// Gaussian read noise, seeded.
    pub fn draw(n: usize, probes: usize, read_noise: f64, seed: u64) -> Self {
        Self::draw_rectangular(n, n, probes, read_noise, None, seed).expect("read noise of the study is valid")
    }

    /// `ports` ports, `elements` elements, `probes >= elements` probes (the first `elements` the
    /// basis probes), read noise and optional photons a frame (Poisson), seeded.
    pub fn draw_rectangular(
        ports: usize,
        elements: usize,
        probes: usize,
        read_noise: f64,
        photons: Option<f64>,
        seed: u64,
    ) -> Result<Self> {
        let mut rng = StdRng::seed_from_u64(seed);
        let truth: Vec<C64> = (0..ports * elements).map(|_| complex_gaussian(&mut rng)).collect();
        let fields: Vec<C64> = (0..probes)
            .flat_map(|j| {
                let mut f: Vec<C64> = if j < elements {
                    (0..elements)
                        .map(|k| C64::new(if k == j { 1.0 } else { 0.0 }, 0.0))
                        .collect()
                } else {
                    (0..elements).map(|_| complex_gaussian(&mut rng)).collect()
                };
                if j >= elements {
                    f[0] += FLAT_AMPLITUDE;
                }
                f
            })
            .collect();
        let mut intensities: Vec<f64> = fields
            .chunks_exact(elements)
            .flat_map(|f| {
                truth
                    .chunks_exact(elements)
                    .map(|a| a.iter().zip(f).map(|(a, f)| a * f).sum::<C64>().norm_sqr())
                    .collect::<Vec<f64>>()
            })
            .collect();
        add_bench_noise(&mut intensities, read_noise, photons, &mut rng)?;
        Ok(Self {
            ports,
            elements,
            truth,
            fields,
            intensities,
        })
    }
}
