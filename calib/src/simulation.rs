//! Simulated bench intensities of probe commands through a lantern model: shot noise of
//! `photons` per unit intensity (Poisson, `y = counts / photons`), then Gaussian read noise of
//! standard deviation `read_noise` times the mean intensity. Seeded.

use lantern_model::shot_noise::draw_photon_counts;
use lantern_model::{LanternModel, ModelError};
use rand::SeedableRng;
use rand::rngs::StdRng;
use rand_distr::{Distribution, StandardNormal};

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
    let mut rng = StdRng::seed_from_u64(noise.seed);
    let mut y = lantern.intensities_batch(commands);
    add_bench_noise(&mut y, noise.read_noise, noise.photons, &mut rng)?;
    Ok(y)
}

/// Replaces noise-free intensities `y` by the bench's: Poisson counts of `photons` per unit
/// intensity over `photons`, if given, then Gaussian read noise of `read_noise` times their mean.
pub(crate) fn add_bench_noise(y: &mut [f64], read_noise: f64, photons: Option<f64>, rng: &mut StdRng) -> Result<()> {
    require_noise(read_noise, photons)?;
    if let Some(photons) = photons {
        draw_photon_counts(y, photons, rng);
    }
    let sigma = read_noise * y.iter().sum::<f64>() / y.len() as f64;
    for v in y.iter_mut() {
        let e: f64 = StandardNormal.sample(rng);
        *v += sigma * e;
    }
    Ok(())
}

/// Checks noise parameters: read noise a finite fraction >= 0, photons finite and > 0.
pub(crate) fn require_noise(read_noise: f64, photons: Option<f64>) -> Result<()> {
    if !(read_noise.is_finite() && read_noise >= 0.0) {
        return Err(ModelError::Parameter {
            name: "read noise",
            value: read_noise,
            expected: "a finite fraction >= 0 of the mean intensity".into(),
        }
        .into());
    }
    if let Some(photons) = photons {
        lantern_model::error::require_positive("photons", photons)?;
    }
    Ok(())
}
