//! Richardson's extrapolation of a beam-propagated basis in the axial step.
//!
//! The staggered Crank-Nicolson scheme is second order, its error even in dz up to an end term of
//! the order of `(gamma dz_end)^3` (the end steps are an eighth of dz), and the error is a phase:
//! each supermode gathers `2 atan(gamma dz / 2) / dz - gamma` per unit length (in a straight
//! 60 mm fibre of the paper's entrance, tens of radians at dz = 50 um; docs/validation.md). A
//! field extrapolated linearly, `(4 f(dz/2) - f(dz)) / 3`, cancels the second-order term of
//! `exp(i phi)` only while `phi` is small, and over a lantern it is not. At the entrance, a port's
//! field is `sum_k c_k u_k + r` over the entrance's guided LP modes `u_k` (more than 99.8 % of its
//! power for the paper's lantern) and a small remainder `r`; assuming each `c_k` carries one
//! error, `c_k(dz) = c_k exp(e_k dz^2 + ...)`, the extrapolation is made on `log c_k`,
//! `c_k = c_k(dz/2) (c_k(dz/2) / c_k(dz))^(1/3)`, after turning the coarse solve by the port's
//! common phase (a phase per port changes no port intensity), and linearly on coefficients too
//! small for a logarithm; the remainder is the fine solve's (extrapolating it linearly did slightly
//! worse on the paper's lantern). The cube root is taken on the principal branch, right only while
//! each coefficient's phase changes by less than pi between the two solves: the largest change
//! among the coefficients that carry light is returned with the field, so a caller can say when
//! the branch is in doubt ([`BRANCH_IN_DOUBT_RAD`]). Where a coefficient is a sum of supermodes
//! with different errors the assumption fails; halving the steps (the convergence tests) is the
//! check.

use num_complex::Complex64 as C64;

use crate::error::Result;
use crate::fibre_modes::StepIndexFibre;
use crate::grid::Grid;
use crate::input_basis::InputBasis;
use crate::lantern_geometry::LanternGeometry;

/// Coefficients below this fraction of a port's largest are extrapolated linearly.
const SMALLEST_LOGARITHM: f64 = 1e-3;

/// A coefficient's phase change between the solves beyond which the principal branch of its
/// cube root may be the wrong one (pi would be certain ambiguity; half of it leaves the margin of
/// an error term that is not quite quadratic).
pub const BRANCH_IN_DOUBT_RAD: f64 = std::f64::consts::FRAC_PI_2;

/// An extrapolated entrance field.
#[derive(Debug, Clone)]
pub struct Extrapolated {
    pub field: Vec<C64>,
    /// The largest phase change of a log-extrapolated coefficient between the two solves (rad).
    pub largest_phase_change_rad: f64,
}

/// The entrance's guided LP modes (the cladding in the jacket), sampled on `window` and
/// orthonormalised (symmetrically, so each stays closest to itself).
pub fn entrance_modes(geometry: &LanternGeometry, window: &Grid) -> Result<InputBasis> {
    let fibre = StepIndexFibre {
        core_radius_um: geometry.cladding_radius_um,
        core_index: geometry.cladding_index,
        cladding_index: geometry.jacket_index,
        wavelength_um: geometry.wavelength_um,
    };
    let modes = fibre.guided_modes()?;
    let fields = modes
        .iter()
        .flat_map(|m| fibre.sample(m, window, 0.0, 0.0).into_iter().map(|v| C64::new(v, 0.0)))
        .collect();
    let labels = modes.iter().map(|m| m.label()).collect();
    InputBasis::new(window.clone(), fields, labels)?.orthonormalised()
}

/// Richardson's extrapolation of one port's entrance field from a solve at `dz` (`coarse`) and
/// one at `dz / 2` (`fine`), both on the modes' window.
pub fn extrapolate(coarse: &[C64], fine: &[C64], modes: &InputBasis) -> Extrapolated {
    let overlap: C64 = coarse.iter().zip(fine).map(|(c, f)| c.conj() * f).sum();
    let turn = if overlap.norm() > 0.0 {
        overlap / overlap.norm()
    } else {
        C64::new(1.0, 0.0)
    };
    let coarse: Vec<C64> = coarse.iter().map(|c| c * turn).collect();
    let (a, b) = (modes.project(&coarse), modes.project(fine));
    let largest = b.iter().map(|z| z.norm()).fold(0.0, f64::max);
    let linear = |c: C64, f: C64| (4.0 * f - c) / 3.0;
    let mut largest_phase_change_rad = 0.0f64;
    let coefficients: Vec<C64> = a
        .iter()
        .zip(&b)
        .map(|(&c, &f)| {
            if c.norm().min(f.norm()) > SMALLEST_LOGARITHM * largest {
                largest_phase_change_rad = largest_phase_change_rad.max((f / c).arg().abs());
                f * (f / c).powf(1.0 / 3.0)
            } else {
                linear(c, f)
            }
        })
        .collect();
    let in_modes_fine = modes.synthesize(&b);
    let field = modes
        .synthesize(&coefficients)
        .iter()
        .zip(fine.iter().zip(&in_modes_fine))
        .map(|(m, (f, fm))| m + (f - fm))
        .collect();
    Extrapolated {
        field,
        largest_phase_change_rad,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A straight lantern whose entrance, `cladding_radius_um` in its jacket, guides several modes.
    fn entrance(cladding_radius_um: f64) -> LanternGeometry {
        LanternGeometry {
            wavelength_um: 1.55,
            jacket_index: 1.445,
            cladding_index: 1.4504,
            core_index: 1.46,
            cladding_radius_um,
            length_um: 1000.0,
            taper_factor: 1.0,
            taper: Default::default(),
            cores: vec![crate::lantern_geometry::Core {
                x_um: 0.0,
                y_um: 0.0,
                radius_um: 0.5,
            }],
        }
    }

    /// A field whose mode coefficients carry errors `exp(e dz^2)` (phases of a radian and more
    /// at the coarse step, and an amplitude part) is recovered to the next order, where the
    /// linear extrapolation is off by the size of the phase squared.
    #[test]
    fn the_logarithm_of_phase_errors_is_extrapolated() {
        let grid = Grid::cell_centred(48, 48.0);
        let modes = entrance_modes(&entrance(12.0), &grid).unwrap();
        let k = modes.len();
        assert!(k > 5, "{k} modes");
        let truth: Vec<C64> = (0..k)
            .map(|j| C64::from_polar(1.0 + 0.1 * j as f64, 0.7 * j as f64))
            .collect();
        let errors: Vec<C64> = (0..k)
            .map(|j| C64::new(0.02 * (j % 3) as f64, 0.9 - 0.2 * j as f64))
            .collect();
        // The field at a step h (h = 1: the coarse step), with a remainder that converges linearly.
        let field = |h: f64, tail: f64| -> Vec<C64> {
            let c: Vec<C64> = truth.iter().zip(&errors).map(|(t, e)| t * (e * h * h).exp()).collect();
            let mut f = modes.synthesize(&c);
            f[0] += C64::new(tail * (1.0 + h * h), 0.0);
            f.iter().map(|z| z * C64::from_polar(1.0, 2.0 * h * h)).collect()
        };
        let exact = field(0.0, 0.0);
        let error = |f: &[C64]| -> f64 {
            // Up to the common phase.
            let o: C64 = f.iter().zip(&exact).map(|(a, b)| a.conj() * b).sum();
            let f: Vec<C64> = f.iter().map(|z| z * o / o.norm()).collect();
            let d: f64 = f.iter().zip(&exact).map(|(a, b)| (a - b).norm_sqr()).sum();
            (d / exact.iter().map(|z| z.norm_sqr()).sum::<f64>()).sqrt()
        };
        let (coarse, fine) = (field(0.5, 0.0), field(0.25, 0.0));
        let extrapolated = extrapolate(&coarse, &fine, &modes);
        assert!(extrapolated.largest_phase_change_rad < BRANCH_IN_DOUBT_RAD);
        let ours = error(&extrapolated.field);
        let linear: Vec<C64> = coarse.iter().zip(&fine).map(|(c, f)| (4.0 * f - c) / 3.0).collect();
        let theirs = error(&linear);
        assert!(ours < 1e-12, "log extrapolation off by {ours:e}");
        assert!(theirs > 1e-2, "the linear one should fail here: {theirs:e}");
        // Phase changes beyond the branch's margin are reported.
        let (coarse, fine) = (field(1.5, 0.0), field(0.75, 0.0));
        let doubtful = extrapolate(&coarse, &fine, &modes);
        assert!(
            doubtful.largest_phase_change_rad > BRANCH_IN_DOUBT_RAD,
            "{}",
            doubtful.largest_phase_change_rad
        );
    }

    /// A coefficient too small for a logarithm is extrapolated linearly, and light outside the
    /// guided modes is the fine solve's.
    #[test]
    fn small_coefficients_and_the_remainder() {
        let grid = Grid::cell_centred(40, 40.0);
        let modes = entrance_modes(&entrance(10.0), &grid).unwrap();
        let k = modes.len();
        // Modes 0 and 2 with phase errors of their own; mode 1 with 1e-5 of mode 0's amplitude,
        // below the logarithm's threshold.
        let at = |h: f64| -> Vec<C64> {
            (0..k)
                .map(|j| match j {
                    0 => C64::from_polar(1.0, 0.3 * h * h),
                    1 => C64::new(1e-5 * (1.0 + h * h), 0.0),
                    2 => C64::from_polar(0.7, -0.2 * h * h),
                    _ => C64::default(),
                })
                .collect()
        };
        let remainder = |h: f64| -> Vec<C64> {
            // A corner pixel's light, orthogonal to the modes once projected out.
            let mut r = vec![C64::default(); grid.len()];
            r[0] = C64::new(0.1 * (1.0 + h * h), 0.0);
            let inside = modes.synthesize(&modes.project(&r));
            r.iter().zip(&inside).map(|(a, b)| a - b).collect()
        };
        let field = |h: f64| -> Vec<C64> {
            modes
                .synthesize(&at(h))
                .iter()
                .zip(&remainder(h))
                .map(|(m, r)| m + r)
                .collect()
        };
        let out = extrapolate(&field(1.0), &field(0.5), &modes);
        let c = modes.project(&out.field);
        // Up to the common phase: the relative phase of modes 0 and 2 extrapolated to none.
        assert!((c[0].norm() - 1.0).abs() < 1e-12, "{:?}", c[0]);
        assert!((c[2] / c[0] - C64::new(0.7, 0.0)).norm() < 1e-12, "{:?}", c[2] / c[0]);
        assert!((c[1].norm() - 1e-5).abs() < 1e-6, "linear: {:?}", c[1]);
        let rest: Vec<C64> = out
            .field
            .iter()
            .zip(&modes.synthesize(&c))
            .map(|(a, b)| a - b)
            .collect();
        let fine_rest = remainder(0.5);
        let d: f64 = rest
            .iter()
            .zip(&fine_rest)
            .map(|(a, b)| (a - b).norm())
            .fold(0.0, f64::max);
        assert!(d < 1e-12, "the remainder is the fine solve's: {d:e}");
        // The relative phase changed by 0.5 x 0.75 rad between the solves, shared by the two.
        assert!(
            (0.1..=0.375 + 1e-12).contains(&out.largest_phase_change_rad),
            "{}",
            out.largest_phase_change_rad
        );
    }
}
