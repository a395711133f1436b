//! The paper's complementary temporal filters (Sengupta et al. 2024, section 5, after Gavel et
//! al. 2014): with `alpha = exp(-2 pi f_cutoff / f_loop)`,
//! `H_n = alpha H_{n-1} + alpha (c_n - c_{n-1})` (high pass, on the pyramid's reconstruction) and
//! `L_n = alpha L_{n-1} + (1 - alpha) c_n` (low pass, on the lantern's). Started from rest
//! (`H = L = c_{-1} = 0`) on the same signal they sum to it exactly, `H_n + L_n = c_n`.

use num_complex::Complex64 as C64;

/// `alpha = exp(-2 pi f_cutoff / f_loop)`.
pub fn filter_alpha(cutoff_hz: f64, loop_rate_hz: f64) -> f64 {
    (-2.0 * std::f64::consts::PI * cutoff_hz / loop_rate_hz).exp()
}

/// `F_H(omega) = alpha (1 - e^{-i omega}) / (1 - alpha e^{-i omega})`, `omega = 2 pi f / f_loop`.
pub fn high_pass_response(alpha: f64, omega: f64) -> C64 {
    let z = C64::from_polar(1.0, -omega);
    alpha * (1.0 - z) / (1.0 - alpha * z)
}

/// `F_L(omega) = (1 - alpha) / (1 - alpha e^{-i omega})`.
pub fn low_pass_response(alpha: f64, omega: f64) -> C64 {
    (1.0 - alpha) / (1.0 - alpha * C64::from_polar(1.0, -omega))
}

/// Which half of the split a filter keeps.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Band {
    High,
    Low,
}

/// One of the two filters, on a vector signal (one state per mode).
#[derive(Debug, Clone)]
pub struct TemporalFilter {
    band: Band,
    alpha: f64,
    output: Vec<f64>,
    previous_input: Vec<f64>,
}

impl TemporalFilter {
    /// A filter at rest on `n` modes.
    pub fn new(band: Band, alpha: f64, n: usize) -> Self {
        Self {
            band,
            alpha,
            output: vec![0.0; n],
            previous_input: vec![0.0; n],
        }
    }

    /// Filters the next sample `c_n` and returns the output.
    pub fn step(&mut self, input: &[f64]) -> &[f64] {
        assert_eq!(input.len(), self.output.len(), "filter input");
        let a = self.alpha;
        for ((y, p), &c) in self.output.iter_mut().zip(&mut self.previous_input).zip(input) {
            *y = match self.band {
                Band::High => a * *y + a * (c - *p),
                Band::Low => a * *y + (1.0 - a) * c,
            };
            *p = c;
        }
        &self.output
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_two_halves_sum_to_the_signal() {
        let alpha = filter_alpha(30.0, 800.0);
        let (mut high, mut low) = (
            TemporalFilter::new(Band::High, alpha, 2),
            TemporalFilter::new(Band::Low, alpha, 2),
        );
        for n in 0..500 {
            let c = [(0.1 * n as f64).sin() + 0.3, ((n * n) % 7) as f64 - 3.0];
            let (h, l) = (high.step(&c).to_vec(), low.step(&c).to_vec());
            for i in 0..2 {
                assert!((h[i] + l[i] - c[i]).abs() < 1e-12, "frame {n}");
            }
        }
    }

    #[test]
    fn responses_match_the_paper_and_sum_to_one() {
        let alpha = filter_alpha(30.0, 800.0);
        for f_hz in [0.0, 5.0, 30.0, 100.0, 399.0] {
            let omega = 2.0 * std::f64::consts::PI * f_hz / 800.0;
            let sum = high_pass_response(alpha, omega) + low_pass_response(alpha, omega);
            assert!((sum - 1.0).norm() < 1e-12, "{f_hz} Hz");
        }
        // The low pass is flat at DC, and its -3 dB point lies close to f_cutoff (the paper's
        // reason for the 2 pi in alpha): |F_L|^2 = 1/2 within 10 % of 30 Hz.
        assert!((low_pass_response(alpha, 0.0) - 1.0).norm() < 1e-12);
        let half_power = |f: f64| low_pass_response(alpha, 2.0 * std::f64::consts::PI * f / 800.0).norm_sqr() - 0.5;
        let (mut lo, mut hi) = (1.0, 200.0);
        for _ in 0..60 {
            let mid = 0.5 * (lo + hi);
            if half_power(mid) > 0.0 { lo = mid } else { hi = mid }
        }
        assert!((lo - 30.0).abs() < 3.0, "-3 dB at {lo} Hz");
    }

    #[test]
    fn filtered_sinusoids_have_the_analytic_gain() {
        // Steady-state amplitude of a filtered sinusoid equals |F(omega)|.
        let alpha = filter_alpha(30.0, 800.0);
        for (band, response) in [
            (Band::High, high_pass_response as fn(f64, f64) -> C64),
            (Band::Low, low_pass_response),
        ] {
            for f_hz in [3.0, 30.0, 120.0] {
                let omega = 2.0 * std::f64::consts::PI * f_hz / 800.0;
                let mut filter = TemporalFilter::new(band, alpha, 1);
                let mut peak: f64 = 0.0;
                for n in 0..4000 {
                    let y = filter.step(&[(omega * n as f64).cos()])[0];
                    if n >= 2000 {
                        peak = peak.max(y.abs());
                    }
                }
                let want = response(alpha, omega).norm();
                assert!(
                    (peak - want).abs() < 0.01 * want + 1e-3,
                    "{band:?} {f_hz} Hz: {peak} vs {want}"
                );
            }
        }
    }
}
