//! Guided LP modes of a step-index fibre in the weakly guiding (scalar) approximation
//! (Gloge 1971; Snyder & Love 1983, ch. 14).
//!
//! With core radius `a`, core and cladding indices `n1 > n2`, `k = 2 pi / lambda` and
//! `V = k a sqrt(n1^2 - n2^2)`, mode LP_lm has `u = a sqrt(k^2 n1^2 - beta^2)` and
//! `w = sqrt(V^2 - u^2)` at the m-th root in `(0, V)` of the characteristic equation
//! `u J_{l+1}(u) / J_l(u) = w K_{l+1}(w) / K_l(w)`, and field
//! `J_l(u r / a) / J_l(u)` in the core, `K_l(w r / a) / K_l(w)` outside, times `cos(l t)` or
//! `sin(l t)`. LP_lm is cut off where `V` is the m-th zero of `J_{l-1}` (LP01 never).

use puruspe::{Jn, Kn};

use crate::error::{ModelError, Result, require_positive};
use crate::grid::Grid;

/// A step-index fibre: all lengths in micrometres.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepIndexFibre {
    pub core_radius_um: f64,
    pub core_index: f64,
    pub cladding_index: f64,
    pub wavelength_um: f64,
}

/// The azimuthal dependence of a mode with `l > 0`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Orientation {
    /// `l = 0`: no azimuthal dependence.
    Symmetric,
    Cos,
    Sin,
}

/// One guided LP mode.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LpMode {
    pub l: usize,
    pub m: usize,
    pub orientation: Orientation,
    /// Normalised transverse wavenumber in the core.
    pub u: f64,
    /// Normalised decay constant in the cladding.
    pub w: f64,
    pub effective_index: f64,
}

impl LpMode {
    /// Label such as `LP21 cos`.
    pub fn label(&self) -> String {
        match self.orientation {
            Orientation::Symmetric => format!("LP{}{}", self.l, self.m),
            Orientation::Cos => format!("LP{}{} cos", self.l, self.m),
            Orientation::Sin => format!("LP{}{} sin", self.l, self.m),
        }
    }
}

impl StepIndexFibre {
    /// Checks the parameters: positive lengths, `n1 > n2 >= 1`.
    pub fn validated(self) -> Result<Self> {
        require_positive("core_radius_um", self.core_radius_um)?;
        require_positive("wavelength_um", self.wavelength_um)?;
        require_positive("cladding_index", self.cladding_index)?;
        if self.core_index.is_nan() || self.core_index <= self.cladding_index {
            return Err(ModelError::Parameter {
                name: "core_index",
                value: self.core_index,
                expected: format!("greater than the cladding index {}", self.cladding_index),
            });
        }
        Ok(self)
    }

    /// Numerical aperture `sqrt(n1^2 - n2^2)`.
    pub fn numerical_aperture(&self) -> f64 {
        (self.core_index.powi(2) - self.cladding_index.powi(2)).sqrt()
    }

    /// Normalised frequency `V = 2 pi a NA / lambda`.
    pub fn v_number(&self) -> f64 {
        2.0 * std::f64::consts::PI * self.core_radius_um * self.numerical_aperture() / self.wavelength_um
    }

    /// Effective index of a mode of normalised transverse wavenumber `u`.
    pub fn effective_index(&self, u: f64) -> f64 {
        let k = 2.0 * std::f64::consts::PI / self.wavelength_um;
        (self.core_index.powi(2) - (u / (k * self.core_radius_um)).powi(2)).sqrt()
    }

    /// Roots `u` of the LP_l characteristic equation in `(0, V)`, ascending (m = 1, 2, ...).
    pub fn roots(&self, l: usize) -> Vec<f64> {
        let v = self.v_number();
        let g = |u: f64| characteristic(l, u, (v * v - u * u).max(0.0).sqrt());
        // The roots of one l are separated by more than the zeros of J_l (about pi apart);
        // sampling at pi/64 cannot step over a pair.
        let samples = ((v / (std::f64::consts::PI / 64.0)).ceil() as usize).max(64);
        let lo = v * 1e-9;
        let hi = v * (1.0 - 1e-12);
        let mut roots = Vec::new();
        let mut u_prev = lo;
        let mut g_prev = g(lo);
        for i in 1..=samples {
            let u = lo + (hi - lo) * i as f64 / samples as f64;
            let gu = g(u);
            if g_prev == 0.0 {
                roots.push(u_prev);
            } else if g_prev.signum() != gu.signum() && gu != 0.0 {
                roots.push(bisect(&g, u_prev, u, g_prev));
            }
            u_prev = u;
            g_prev = gu;
        }
        roots
    }

    /// Every guided LP mode, each `l > 0` in its cos and sin orientation, by descending
    /// effective index (cos before sin).
    pub fn guided_modes(&self) -> Result<Vec<LpMode>> {
        let fibre = self.validated()?;
        let v = fibre.v_number();
        let mut modes = Vec::new();
        for l in 0.. {
            let roots = fibre.roots(l);
            if roots.is_empty() {
                break;
            }
            for (i, &u) in roots.iter().enumerate() {
                let base = LpMode {
                    l,
                    m: i + 1,
                    orientation: Orientation::Symmetric,
                    u,
                    w: (v * v - u * u).sqrt(),
                    effective_index: fibre.effective_index(u),
                };
                if l == 0 {
                    modes.push(base);
                } else {
                    modes.push(LpMode {
                        orientation: Orientation::Cos,
                        ..base
                    });
                    modes.push(LpMode {
                        orientation: Orientation::Sin,
                        ..base
                    });
                }
            }
        }
        modes.sort_by(|a, b| b.effective_index.total_cmp(&a.effective_index));
        Ok(modes)
    }

    /// Squared norm `integral |psi|^2 dA` (um^2) of the unnormalised field of `mode`, from the
    /// Lommel integrals `int_0^a J_l(ur/a)^2 r dr = a^2/2 (J_l^2 - J_{l-1} J_{l+1})(u)` and
    /// `int_a^inf K_l(wr/a)^2 r dr = a^2/2 (K_{l-1} K_{l+1} - K_l^2)(w)`.
    fn power_um2(&self, mode: &LpMode) -> f64 {
        let (l, u, w) = (mode.l as u32, mode.u, mode.w);
        let a2 = self.core_radius_um.powi(2);
        let jl = Jn(l, u);
        let (jm, jp) = (bessel_j_signed(l as i64 - 1, u), Jn(l + 1, u));
        let kl = Kn(l, w);
        let (km, kp) = (Kn(l.abs_diff(1), w), Kn(l + 1, w));
        let core = 0.5 * a2 * (1.0 - jm * jp / (jl * jl));
        let cladding = 0.5 * a2 * (km * kp / (kl * kl) - 1.0);
        let angular = if mode.l == 0 {
            2.0 * std::f64::consts::PI
        } else {
            std::f64::consts::PI
        };
        angular * (core + cladding)
    }

    /// Field of `mode` at `(x_um, y_um)` from the fibre axis, normalised to unit power
    /// (`integral |psi|^2 dA = 1` with `dA` in um^2).
    pub fn field_at(&self, mode: &LpMode, x_um: f64, y_um: f64) -> f64 {
        self.field_fn(mode)(x_um, y_um)
    }

    /// The field of `mode` sampled on `grid` (micrometres) for a fibre centred at
    /// `(centre_x_um, centre_y_um)`, normalised to unit continuous power.
    pub fn sample(&self, mode: &LpMode, grid: &Grid, centre_x_um: f64, centre_y_um: f64) -> Vec<f64> {
        let f = self.field_fn(mode);
        grid.evaluate(|x, y| f(x - centre_x_um, y - centre_y_um))
    }

    fn field_fn(&self, mode: &LpMode) -> impl Fn(f64, f64) -> f64 + use<> {
        let norm = 1.0 / self.power_um2(mode).sqrt();
        let (l, u, w, a) = (mode.l as u32, mode.u, mode.w, self.core_radius_um);
        let (jl, kl) = (Jn(l, u), Kn(l, w));
        let orientation = mode.orientation;
        move |x: f64, y: f64| {
            let r = (x * x + y * y).sqrt();
            let radial = if r < a {
                Jn(l, u * r / a) / jl
            } else {
                Kn(l, w * r / a) / kl
            };
            let t = y.atan2(x);
            let angular = match orientation {
                Orientation::Symmetric => 1.0,
                Orientation::Cos => (l as f64 * t).cos(),
                Orientation::Sin => (l as f64 * t).sin(),
            };
            norm * radial * angular
        }
    }
}

/// `J_n(x)` for a signed integer order (`J_{-n} = (-1)^n J_n`).
fn bessel_j_signed(n: i64, x: f64) -> f64 {
    let v = Jn(n.unsigned_abs() as u32, x);
    if n < 0 && n % 2 != 0 { -v } else { v }
}

/// `u J_{l+1}(u) - w J_l(u) K_{l+1}(w) / K_l(w)`: the characteristic equation multiplied
/// through by `J_l(u)`, so it has no poles; its zeros in `(0, V)` are exactly the modes
/// (`J_l` and `J_{l+1}` share no zero).
fn characteristic(l: usize, u: f64, w: f64) -> f64 {
    u * Jn(l as u32 + 1, u) - w * k_ratio(l, w) * Jn(l as u32, u)
}

/// `K_{l+1}(w) / K_l(w)` by the upward recurrence `r_l = 1 / r_{l-1} + 2 l / w` (from
/// `K_{l+1} = K_{l-1} + (2l / w) K_l`), which stays finite where `K_l` itself overflows.
fn k_ratio(l: usize, w: f64) -> f64 {
    let mut r = Kn(1, w) / Kn(0, w);
    for k in 1..=l {
        r = 1.0 / r + 2.0 * k as f64 / w;
    }
    r
}

/// Bisection to machine precision on a bracket with `g(lo)` of sign `g_lo`.
fn bisect(g: &impl Fn(f64) -> f64, mut lo: f64, mut hi: f64, g_lo: f64) -> f64 {
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if mid <= lo || mid >= hi {
            break;
        }
        let gm = g(mid);
        if gm == 0.0 {
            return mid;
        }
        if gm.signum() == g_lo.signum() {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fibre_with_v(v: f64) -> StepIndexFibre {
        let n1: f64 = 1.4504;
        let n2 = (n1 * n1 - 0.125f64.powi(2)).sqrt();
        StepIndexFibre {
            core_radius_um: v * 1.55 / (2.0 * std::f64::consts::PI * 0.125),
            core_index: n1,
            cladding_index: n2,
            wavelength_um: 1.55,
        }
    }

    /// Cut-off values of V (zeros of J_{l-1}) bound the mode count: 19 modes with
    /// orientations for V in (8.417, 8.654), 23 at the paper's V = 9.37.
    #[test]
    fn mode_counts_follow_the_cutoffs() {
        for (v, count) in [
            (1.0, 1),
            (2.3, 1),
            (2.5, 3),
            (3.9, 6),
            (8.42, 19),
            (8.5, 19),
            (8.65, 19),
            (8.66, 21),
            (9.3741, 23),
        ] {
            let modes = fibre_with_v(v).guided_modes().unwrap();
            assert_eq!(
                modes.len(),
                count,
                "V = {v}: {:?}",
                modes.iter().map(|m| m.label()).collect::<Vec<_>>()
            );
        }
    }

    #[test]
    fn roots_satisfy_the_original_characteristic_equation() {
        let fibre = fibre_with_v(9.37);
        for mode in fibre.guided_modes().unwrap() {
            let (l, u, w) = (mode.l as i64, mode.u, mode.w);
            // u J_{l-1}/J_l = -w K_{l-1}/K_l (Gloge's form).
            let lhs = u * bessel_j_signed(l - 1, u) / Jn(l as u32, u);
            let rhs = -w * Kn((l - 1).unsigned_abs() as u32, w) / Kn(l as u32, w);
            assert!(
                (lhs - rhs).abs() < 1e-9 * (1.0 + lhs.abs()),
                "{}: {lhs} vs {rhs}",
                mode.label()
            );
        }
    }

    #[test]
    fn fields_are_orthonormal_on_a_fine_grid() {
        let fibre = fibre_with_v(5.0);
        let a = fibre.core_radius_um;
        let grid = Grid::cell_centred(480, 8.0 * a);
        let modes = fibre.guided_modes().unwrap();
        let fields: Vec<Vec<f64>> = modes.iter().map(|m| fibre.sample(m, &grid, 0.0, 0.0)).collect();
        for i in 0..fields.len() {
            for k in 0..=i {
                let dot: f64 = fields[i].iter().zip(&fields[k]).map(|(p, q)| p * q).sum::<f64>() * grid.weight();
                let want = if i == k { 1.0 } else { 0.0 };
                assert!(
                    (dot - want).abs() < 2e-4,
                    "<{}, {}> = {dot}",
                    modes[i].label(),
                    modes[k].label()
                );
            }
        }
    }

    #[test]
    fn invalid_fibres_are_refused() {
        let mut f = fibre_with_v(3.0);
        f.core_index = f.cladding_index;
        assert!(f.guided_modes().is_err());
        let mut f = fibre_with_v(3.0);
        f.core_radius_um = f64::NAN;
        assert!(f.guided_modes().is_err());
    }
}
