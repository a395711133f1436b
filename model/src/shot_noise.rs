//! Photon (shot) noise on intensities: each value `I` becomes `k / photons` with `k` a Poisson
//! count of mean `photons x I`, where `photons` is what a frame of unit intensity collects. The
//! one draw every simulated detector of the workspace uses (the bench, the loop's lantern, the
//! network's training frames), so that they share a convention and a random stream's use.

use rand::Rng;
use rand_distr::{Distribution, Poisson};

/// Replaces every intensity by its photon count over `photons`, drawn from `rng` in order. A
/// value <= 0 (no light) counts 0 and draws nothing.
pub fn draw_photon_counts<R: Rng + ?Sized>(intensities: &mut [f64], photons: f64, rng: &mut R) {
    for v in intensities.iter_mut() {
        let mean = photons * v.max(0.0);
        let count = if mean > 0.0 {
            Poisson::new(mean).map_or(0.0, |law| law.sample(rng))
        } else {
            0.0
        };
        *v = count / photons;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand::rngs::StdRng;

    /// Whole counts over `photons`; no light counts 0 and leaves the stream where it was, so a
    /// dark port does not shift the draws of the ports after it.
    #[test]
    fn counts_are_whole_and_dark_values_draw_nothing() {
        let photons = 20.0;
        let mut with_dark = vec![0.3, 0.0, -1e-9, 0.7];
        let mut lit = vec![0.3, 0.7];
        draw_photon_counts(&mut with_dark, photons, &mut StdRng::seed_from_u64(4));
        draw_photon_counts(&mut lit, photons, &mut StdRng::seed_from_u64(4));
        assert_eq!([with_dark[1], with_dark[2]], [0.0, 0.0]);
        assert_eq!([with_dark[0], with_dark[3]], [lit[0], lit[1]]);
        assert!(
            with_dark
                .iter()
                .all(|v| (v * photons - (v * photons).round()).abs() < 1e-12)
        );
    }
}
