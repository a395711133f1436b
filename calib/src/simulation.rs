//! Simulated bench intensities of probe commands through a lantern model: shot noise of
//! `photons` per unit intensity (Poisson, `y = counts / photons`), then Gaussian read noise of
//! standard deviation `read_noise` times the mean intensity. Seeded.

use lantern_model::{LanternModel, ModelError};
use rand::SeedableRng;
use rand::rngs::StdRng;
use rand_distr::{Distribution, Poisson, StandardNormal};

use crate::error::Result;

/// Noise of a simulated bench.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BenchNoise {
    /// Read noise, a fraction of the mean intensity.
    pub read_noise: f64,
    /// Photons per unit intensity (a flat frame of throughput 1 collects this many), if any.
    pub photons: Option<f64>,
    pub seed: u64,
}

/// Intensities `[Q x N]` of `commands` `[Q x M]` through `lantern`.
pub fn simulate_intensities(lantern: &LanternModel, commands: &[f64], noise: BenchNoise) -> Result<Vec<f64>> {
    let m = lantern.n_modes();
    if commands.is_empty() || commands.len() % m != 0 {
        return Err(ModelError::Shape {
            origin: "lantern".into(),
            array: "commands".into(),
            found: vec![commands.len()],
            expected: format!("[Q, {m}] (the lantern's modes)"),
        }
        .into());
    }
    if !(noise.read_noise.is_finite() && noise.read_noise >= 0.0) {
        return Err(ModelError::Parameter {
            name: "read noise",
            value: noise.read_noise,
            expected: "a finite fraction >= 0 of the mean intensity".into(),
        }
        .into());
    }
    let mut rng = StdRng::seed_from_u64(noise.seed);
    let mut y = lantern.intensities_batch(commands);
    if let Some(photons) = noise.photons {
        lantern_model::error::require_positive("photons", photons)?;
        for v in &mut y {
            let mean = (v.max(0.0) * photons).max(f64::MIN_POSITIVE);
            let counts: f64 = Poisson::new(mean).map(|d| d.sample(&mut rng)).unwrap_or(0.0);
            *v = counts / photons;
        }
    }
    let sigma = noise.read_noise * y.iter().sum::<f64>() / y.len() as f64;
    for v in &mut y {
        let e: f64 = StandardNormal.sample(&mut rng);
        *v += sigma * e;
    }
    Ok(y)
}
