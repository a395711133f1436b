//! Random characterization problems for tests, the study and the benchmark: `A` with complex
//! Gaussian entries `CN(0, 1)`; the `N` basis probes `e_k`, then queries `f = g + 2 e_0`
//! with `g ~ CN(0, I)` (a dominant flat component, as phase screens of moderate stroke give); Gaussian read noise of standard deviation `read_noise` times the mean intensity.

use lantern_model::C64;
use lantern_model::propagation::intensities;
use rand::SeedableRng;
use rand::rngs::StdRng;
use rand_distr::{Distribution, StandardNormal};

/// Flat component of the queries, twice the RMS of each random coordinate.
pub const FLAT_AMPLITUDE: f64 = 2.0;

/// A drawn problem: the truth and its probes.
#[derive(Debug, Clone)]
pub struct SyntheticProblem {
    pub n: usize,
    /// `A` `[N x N]`.
    pub truth: Vec<C64>,
    /// `[Q x N]`.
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
    /// `n` ports, `probes >= n` probes (the first `n` the basis probes), seeded.
    pub fn draw(n: usize, probes: usize, read_noise: f64, seed: u64) -> Self {
        let mut rng = StdRng::seed_from_u64(seed);
        let truth: Vec<C64> = (0..n * n).map(|_| complex_gaussian(&mut rng)).collect();
        let fields: Vec<C64> = (0..probes)
            .flat_map(|j| {
                let mut f: Vec<C64> = if j < n {
                    (0..n).map(|k| C64::new(if k == j { 1.0 } else { 0.0 }, 0.0)).collect()
                } else {
                    (0..n).map(|_| complex_gaussian(&mut rng)).collect()
                };
                if j >= n {
                    f[0] += FLAT_AMPLITUDE;
                }
                f
            })
            .collect();
        let mut intensities: Vec<f64> = fields.chunks_exact(n).flat_map(|f| intensities(&truth, f)).collect();
        let sigma = read_noise * intensities.iter().sum::<f64>() / intensities.len() as f64;
        for y in &mut intensities {
            let e: f64 = StandardNormal.sample(&mut rng);
            *y += sigma * e;
        }
        Self {
            n,
            truth,
            fields,
            intensities,
        }
    }
}
