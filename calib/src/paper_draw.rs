//! The paper's random aberrations (section 3.2, neural network reconstruction): one coefficient
//! per mode drawn uniformly from [-1, 1], the vector then rescaled to a total RMS drawn uniformly
//! from [0, `max_rms_rad`]. Zernikes are unit RMS, so the vector's norm is the wavefront RMS in
//! radians. The training set of the network, the test sets of `lantern analyze mixed` and the
//! benchmark frames all come from this draw.

use lantern_model::{ModelError, Result};
use rand::SeedableRng;
use rand::rngs::StdRng;
use rand_distr::{Distribution, StandardNormal, Uniform};

/// A seed for the named `stream` of draws made from the user's `seed` (FNV-1a of both), so that,
/// say, a network's training frames never repeat the frames a study draws from the same seed.
pub fn stream_seed(seed: u64, stream: &str) -> u64 {
    seed.to_le_bytes()
        .iter()
        .chain(stream.as_bytes())
        .fold(0xcbf2_9ce4_8422_2325u64, |h, &b| {
            (h ^ b as u64).wrapping_mul(0x0100_0000_01b3)
        })
}

/// `samples` coefficient vectors `[S x modes]` of the paper's draw, from `seed`.
pub fn paper_draw(samples: usize, modes: usize, max_rms_rad: f64, seed: u64) -> Result<Vec<f64>> {
    paper_draw_between(samples, modes, 0.0, max_rms_rad, seed)
}

/// As [`paper_draw`], the RMS uniform in [`min_rms_rad`, `max_rms_rad`].
pub fn paper_draw_between(
    samples: usize,
    modes: usize,
    min_rms_rad: f64,
    max_rms_rad: f64,
    seed: u64,
) -> Result<Vec<f64>> {
    if !(max_rms_rad.is_finite() && max_rms_rad > 0.0) {
        return Err(ModelError::Parameter {
            name: "largest input RMS",
            value: max_rms_rad,
            expected: "> 0 rad".into(),
        });
    }
    if !(min_rms_rad.is_finite() && (0.0..max_rms_rad).contains(&min_rms_rad)) {
        return Err(ModelError::Parameter {
            name: "smallest input RMS",
            value: min_rms_rad,
            expected: format!("in [0, {max_rms_rad}) rad"),
        });
    }
    let mut rng = StdRng::seed_from_u64(seed);
    let coefficient = Uniform::new(-1.0, 1.0).expect("a valid range");
    let rms = Uniform::new(min_rms_rad, max_rms_rad).expect("a valid range");
    let mut out = Vec::with_capacity(samples * modes);
    for _ in 0..samples {
        let c: Vec<f64> = (0..modes).map(|_| coefficient.sample(&mut rng)).collect();
        let norm = c.iter().map(|v| v * v).sum::<f64>().sqrt().max(1e-300);
        let target = rms.sample(&mut rng);
        out.extend(c.iter().map(|v| v * target / norm));
    }
    Ok(out)
}

/// The draw `coefficients` `[S x M]` with higher-order content, as a closed loop leaves it: each
/// screen gets `higher` further coefficients (the modes after the `M`), an isotropic random
/// direction of RMS `higher_rms_rad`, from `seed`. Returns `[S x (M + higher)]`.
pub fn with_higher_order(
    coefficients: &[f64],
    modes: usize,
    higher: usize,
    higher_rms_rad: f64,
    seed: u64,
) -> Result<Vec<f64>> {
    if !(higher_rms_rad.is_finite() && higher_rms_rad >= 0.0) || modes == 0 || coefficients.len() % modes != 0 {
        return Err(ModelError::Parameter {
            name: "higher-order RMS (rad)",
            value: higher_rms_rad,
            expected: format!("a finite RMS >= 0 after [S, {modes}] coefficients"),
        });
    }
    let mut rng = StdRng::seed_from_u64(seed);
    let mut out = Vec::with_capacity(coefficients.len() / modes * (modes + higher));
    for c in coefficients.chunks_exact(modes) {
        out.extend_from_slice(c);
        let direction: Vec<f64> = (0..higher).map(|_| StandardNormal.sample(&mut rng)).collect();
        let norm = direction.iter().map(|v| v * v).sum::<f64>().sqrt().max(1e-300);
        out.extend(direction.iter().map(|v| v * higher_rms_rad / norm));
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The RMS of each vector is uniform on [0, max]: its mean is max / 2, its second moment
    /// max^2 / 3, and the same seed gives the same numbers.
    #[test]
    fn rms_is_uniform_and_seeded() {
        let (s, m) = (20_000, 9);
        let draw = paper_draw(s, m, 1.0, 3).unwrap();
        assert_eq!(draw, paper_draw(s, m, 1.0, 3).unwrap());
        assert_ne!(draw, paper_draw(s, m, 1.0, 4).unwrap());
        assert!(paper_draw(s, m, 0.0, 3).is_err());
        let rms: Vec<f64> = draw
            .chunks(m)
            .map(|c| c.iter().map(|v| v * v).sum::<f64>().sqrt())
            .collect();
        let mean = rms.iter().sum::<f64>() / s as f64;
        let second = rms.iter().map(|r| r * r).sum::<f64>() / s as f64;
        assert!((mean - 0.5).abs() < 0.01, "mean RMS {mean}");
        assert!((second - 1.0 / 3.0).abs() < 0.01, "second moment {second}");
        assert!(rms.iter().all(|&r| r <= 1.0 + 1e-12));
    }

    /// The higher-order part has exactly the RMS asked for, the first modes are kept, and its
    /// direction is isotropic (each coefficient's mean square is RMS^2 / higher).
    #[test]
    fn higher_order_content_has_its_rms() {
        let (s, m, h) = (4000, 3, 5);
        let base = paper_draw(s, m, 1.0, 1).unwrap();
        let out = with_higher_order(&base, m, h, 0.2, 2).unwrap();
        assert_eq!(out.len(), s * (m + h));
        let mut second = vec![0.0; h];
        for (row, b) in out.chunks(m + h).zip(base.chunks(m)) {
            assert_eq!(&row[..m], b);
            let rms = row[m..].iter().map(|v| v * v).sum::<f64>().sqrt();
            assert!((rms - 0.2).abs() < 1e-12, "{rms}");
            for (acc, v) in second.iter_mut().zip(&row[m..]) {
                *acc += v * v / s as f64;
            }
        }
        for v in second {
            assert!((v - 0.04 / h as f64).abs() < 0.1 * 0.04 / h as f64, "{v}");
        }
        assert!(with_higher_order(&base, m, h, f64::NAN, 2).is_err());
    }

    #[test]
    fn streams_differ_from_each_other_and_from_the_seed() {
        let seeds = [stream_seed(1, "a"), stream_seed(1, "b"), stream_seed(2, "a")];
        assert!(seeds[0] != seeds[1] && seeds[0] != seeds[2] && seeds[1] != seeds[2]);
        assert!(seeds.iter().all(|&s| s > 2));
        assert_eq!(stream_seed(1, "a"), seeds[0]);
    }
}
