//! Von Karman phase statistics of one turbulent layer: phase in radians at the wavelength where
//! the Fried parameter `r0` is given, outer scale `L0`, lengths in metres.
//!
//! Covariance (Assemat, Wilson & Gendron 2006, Opt. Express 14, 988), normalised as the von Karman
//! spectrum `0.0229 r0^-5/3 (f^2 + L0^-2)^-11/6` and hcipy's `phase_covariance_von_karman`:
//! `C(r) = (L0/r0)^(5/3) Gamma(11/6) / (2^(5/6) pi^(8/3)) (24/5 Gamma(6/5))^(5/6) x^(5/6) K_{5/6}(x)`,
//! `x = 2 pi r / L0`; the structure function `D(r) = 2 (C(0) - C(r))` tends to `6.88 (r/r0)^(5/3)`
//! for `r << L0`. (The factor is sometimes printed as `2^(1/6) Gamma(11/6) / pi^(8/3)`, twice this
//! one, which would make `D` tend to twice the Kolmogorov law.)

use std::f64::consts::PI;

/// The Kolmogorov constant of `D(r) = K (r/r0)^(5/3)`: `2 (24/5 Gamma(6/5))^(5/6) = 6.8839`.
pub fn kolmogorov_constant() -> f64 {
    2.0 * (24.0 / 5.0 * gamma(1.2)).powf(5.0 / 6.0)
}

/// Von Karman phase statistics for Fried parameter `r0_m` and outer scale `outer_scale_m`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VonKarman {
    /// Fried parameter (m) at the wavelength of the phase.
    pub r0_m: f64,
    /// Outer scale (m).
    pub outer_scale_m: f64,
}

impl VonKarman {
    /// The statistics for `r0_m` and `outer_scale_m` (both positive and finite; not checked here).
    pub fn new(r0_m: f64, outer_scale_m: f64) -> Self {
        Self { r0_m, outer_scale_m }
    }

    /// `(L0/r0)^(5/3) Gamma(11/6) / (2^(5/6) pi^(8/3)) (24/5 Gamma(6/5))^(5/6)`, the factor before
    /// `x^(5/6) K_{5/6}(x)` in `C(r)`.
    fn prefactor(&self) -> f64 {
        (self.outer_scale_m / self.r0_m).powf(5.0 / 3.0) * gamma(11.0 / 6.0)
            / (2f64.powf(5.0 / 6.0) * PI.powf(8.0 / 3.0))
            * (24.0 / 5.0 * gamma(1.2)).powf(5.0 / 6.0)
    }

    /// Phase variance `C(0) = (L0/r0)^(5/3) Gamma(11/6) Gamma(5/6) / (2 pi^(8/3)) (24/5 Gamma(6/5))^(5/6)`
    /// `= 0.0863 (L0/r0)^(5/3)` rad^2 (the limit of `x^nu K_nu(x)` at 0 is `2^(nu-1) Gamma(nu)`).
    pub fn variance(&self) -> f64 {
        self.prefactor() * 2f64.powf(-1.0 / 6.0) * gamma(5.0 / 6.0)
    }

    /// Phase covariance `C(r)` (rad^2) between two points `r_m` apart; `C(0)` at `r_m = 0`.
    pub fn covariance(&self, r_m: f64) -> f64 {
        let x = 2.0 * PI * r_m.abs() / self.outer_scale_m;
        if x < 1e-10 {
            // The correction, of order x^(5/3) C(0), is below 1e-16 C(0) here.
            return self.variance();
        }
        self.prefactor() * x.powf(5.0 / 6.0) * bessel_k(5.0 / 6.0, x)
    }

    /// Structure function `D(r) = 2 (C(0) - C(r))` (rad^2). Below `2 pi r / L0 = 1` the difference
    /// is summed as a series, so `D` keeps full relative precision even when `r << L0`.
    pub fn structure_function(&self, r_m: f64) -> f64 {
        let x = 2.0 * PI * r_m.abs() / self.outer_scale_m;
        if x >= 1.0 {
            return 2.0 * (self.variance() - self.covariance(r_m));
        }
        2.0 * self.prefactor() * small_argument_deficit(5.0 / 6.0, x)
    }
}

/// `2^(nu-1) Gamma(nu) - x^nu K_nu(x)` for `0 < nu < 1` and small `x`, from the ascending series
/// `x^nu K_nu = pi / (2 sin(nu pi)) 2^nu sum_k [(x/2)^2k / (k! Gamma(k+1-nu)) - (x/2)^(2k+2nu) / (k! Gamma(k+1+nu))]`.
fn small_argument_deficit(nu: f64, x: f64) -> f64 {
    let q = 0.25 * x * x;
    let mut sum = 0.0;
    // k-th terms of the two series, (x/2)^(2k+2nu) / (k! Gamma(k+1+nu)) and (x/2)^2k / (k! Gamma(k+1-nu)).
    let mut plus = (0.5 * x).powf(2.0 * nu) / gamma(1.0 + nu);
    let mut minus = 1.0 / gamma(1.0 - nu);
    for k in 1..60 {
        let kf = k as f64;
        sum += plus;
        minus *= q / (kf * (kf - nu));
        sum -= minus;
        plus *= q / (kf * (kf + nu));
        if plus.abs() < 1e-18 * sum.abs() && minus.abs() < 1e-18 * sum.abs() {
            break;
        }
    }
    PI / (2.0 * (nu * PI).sin()) * 2f64.powf(nu) * sum
}

/// Modified Bessel function of the second kind `K_nu(x)`, real order `nu`, `x > 0`.
pub fn bessel_k(nu: f64, x: f64) -> f64 {
    bessel_k_scaled(nu, x) * (-x).exp()
}

/// `exp(x) K_nu(x) = int_0^inf exp(-x (cosh t - 1)) cosh(nu t) dt`, by the trapezoid rule. The
/// integrand is analytic in the strip `|Im t| < pi/2` and decays double-exponentially, so the
/// error falls as `exp(-2 pi d / h)` (`d` up to `pi/2`) times the integrand's size in the strip,
/// which grows as `exp(x (1 - cos d))`: a step `min(0.2, 0.5 / sqrt(x))` keeps it under rounding.
pub fn bessel_k_scaled(nu: f64, x: f64) -> f64 {
    assert!(
        x > 0.0 && x.is_finite(),
        "bessel_k: x = {x} must be positive and finite"
    );
    let h = 0.2f64.min(0.5 / x.sqrt());
    let (step, step_nu) = (h.exp(), (nu * h).exp());
    let (mut e, mut e_nu) = (1.0, 1.0);
    let mut sum = 0.5;
    loop {
        // e = exp(t), e_nu = exp(nu t) at t = k h (by products: the rounding drift stays ~1e-14).
        e *= step;
        e_nu *= step_nu;
        let cosh_minus_one = 0.5 * (e + 1.0 / e) - 1.0;
        let term = (-x * cosh_minus_one).exp() * 0.5 * (e_nu + 1.0 / e_nu);
        sum += term;
        // The integrand decreases monotonically once x sinh t > nu; stop when negligible.
        if term < 1e-18 * sum && x * 0.5 * (e - 1.0 / e) > nu.abs() {
            break;
        }
    }
    sum * h
}

/// Gamma function for real `x` (Lanczos approximation, g = 7, relative error near 1e-15).
pub fn gamma(x: f64) -> f64 {
    if x < 0.5 {
        return PI / ((PI * x).sin() * gamma(1.0 - x));
    }
    const G: f64 = 7.0;
    const P: [f64; 9] = [
        0.999_999_999_999_809_9,
        676.520_368_121_885_1,
        -1_259.139_216_722_402_8,
        771.323_428_777_653_1,
        -176.615_029_162_140_6,
        12.507_343_278_686_905,
        -0.138_571_095_265_720_12,
        9.984_369_578_019_572e-6,
        1.505_632_735_149_311_6e-7,
    ];
    let x = x - 1.0;
    let mut a = P[0];
    for (i, p) in P.iter().enumerate().skip(1) {
        a += p / (x + i as f64);
    }
    let t = x + G + 0.5;
    (2.0 * PI).sqrt() * t.powf(x + 0.5) * (-t).exp() * a
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rel(a: f64, b: f64) -> f64 {
        (a - b).abs() / b.abs()
    }

    #[test]
    fn gamma_matches_known_values() {
        assert!(rel(gamma(0.5), PI.sqrt()) < 1e-14);
        assert!(rel(gamma(5.0), 24.0) < 1e-14);
        assert!(rel(gamma(1.0 / 3.0), 2.678_938_534_707_747_6) < 1e-14);
        // Reflection: Gamma(1/6) Gamma(5/6) = pi / sin(pi/6) = 2 pi.
        assert!(rel(gamma(1.0 / 6.0) * gamma(5.0 / 6.0), 2.0 * PI) < 1e-14);
        assert!(rel(gamma(11.0 / 6.0), 5.0 / 6.0 * gamma(5.0 / 6.0)) < 1e-14);
    }

    #[test]
    fn bessel_k_half_is_elementary() {
        // K_{1/2}(x) = sqrt(pi / (2x)) e^-x exactly.
        for &x in &[1e-6, 1e-3, 0.01, 0.1, 0.5, 1.0, 2.0, 5.0, 10.0, 50.0, 300.0] {
            let exact = (PI / (2.0 * x)).sqrt() * (-x).exp();
            assert!(
                rel(bessel_k(0.5, x), exact) < 1e-13,
                "x = {x}: {} vs {exact}",
                bessel_k(0.5, x)
            );
        }
        // K_{3/2}(x) = sqrt(pi / (2x)) e^-x (1 + 1/x), and K_0(1) to 16 digits.
        for &x in &[0.01, 0.3, 1.0, 7.0] {
            let exact = (PI / (2.0 * x)).sqrt() * (-x).exp() * (1.0 + 1.0 / x);
            assert!(rel(bessel_k(1.5, x), exact) < 1e-13);
        }
        assert!(rel(bessel_k(0.0, 1.0), 0.421_024_438_240_708_3) < 1e-14);
    }

    #[test]
    fn variance_matches_spectrum_integral() {
        let vk = VonKarman::new(0.2, 50.0);
        // Integral of 0.0229 r0^-5/3 (f^2 + L0^-2)^-11/6 over the plane:
        // (3/5) Gamma(11/6)^2 / pi^(8/3) (24/5 Gamma(6/5))^(5/6) (L0/r0)^(5/3).
        let closed = 0.6 * gamma(11.0 / 6.0).powi(2) / PI.powf(8.0 / 3.0)
            * (24.0 / 5.0 * gamma(1.2)).powf(5.0 / 6.0)
            * 250f64.powf(5.0 / 3.0);
        assert!(rel(vk.variance(), closed) < 1e-13);
        assert!(rel(vk.variance() / 250f64.powf(5.0 / 3.0), 0.0863) < 1e-3);
        // The Bessel route tends to the same limit.
        assert!(rel(vk.covariance(1e-7), closed) < 1e-9);
        assert!(vk.covariance(1e-7) < vk.variance());
    }

    #[test]
    fn structure_function_tends_to_kolmogorov() {
        assert!(rel(kolmogorov_constant(), 6.8839) < 1e-4);
        // D(r) / (6.88 (r/r0)^(5/3)) = 1 - c x^(1/3) + O(x^2), x = 2 pi r / L0,
        // c = 2^(5/3) Gamma(11/6) / (4 Gamma(7/6)) = 0.804: the outer scale's first correction.
        let c = 2f64.powf(5.0 / 3.0) * gamma(11.0 / 6.0) / (4.0 * gamma(7.0 / 6.0));
        let vk = VonKarman::new(0.15, 50.0);
        for &r in &[1e-4, 1e-3, 1e-2, 0.083, 0.3] {
            let x = 2.0 * PI * r / 50.0;
            let ratio = vk.structure_function(r) / (kolmogorov_constant() * (r / 0.15f64).powf(5.0 / 3.0));
            assert!(
                (ratio - (1.0 - c * x.cbrt())).abs() < 0.5 * x * x + 1e-12,
                "r = {r}: {ratio}"
            );
        }
        // For L0 -> infinity, D -> 6.88 (r/r0)^(5/3) itself.
        let vk = VonKarman::new(0.15, 1e9);
        for &r in &[1e-3, 0.1, 1.0] {
            assert!(
                rel(vk.structure_function(r), 6.88 * (r / 0.15f64).powf(5.0 / 3.0)) < 2e-3,
                "r = {r}"
            );
        }
        // The series and the difference 2 (C(0) - C(r)) agree where both are accurate.
        let vk = VonKarman::new(0.15, 50.0);
        for &x in &[0.3, 0.7, 0.999] {
            let r = x * 50.0 / (2.0 * PI);
            assert!(
                rel(vk.structure_function(r), 2.0 * (vk.variance() - vk.covariance(r))) < 1e-12,
                "x = {x}"
            );
        }
        // Saturation at 2 C(0) far beyond the outer scale.
        let vk = VonKarman::new(0.15, 10.0);
        assert!(rel(vk.structure_function(1e3), 2.0 * vk.variance()) < 1e-12);
    }
}
