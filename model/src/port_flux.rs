//! What a reconstructor compares: the port intensities as measured, or their shape at the measured
//! total flux.
//!
//! Behind an AO loop the residual's high orders scatter part of the light outside the lantern's
//! guided modes, lowering every port by about the same factor, and a star's brightness is never
//! known to a percent. A reconstructor that compares absolute intensities reads that drop as
//! sensed-mode aberration. Compared at a common total flux, the model is
//! `y~_n(c) = F I_n(c) / S(c)` with `S = sum_n I_n` and `F` the flux it is compared at, and its
//! Jacobian is `dy~_n/dc_a = (F / S) (J_na - (I_n / S) sum_k J_ka)`: the part of the sensed
//! modes' own signal that changes the total flux (second order in their amplitude) is left out
//! alike on both sides, instead of read as a bias.

/// How a reconstructor reads the ports.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum PortFlux {
    /// The intensities as measured (fractions of the light entering the focal plane).
    #[default]
    Absolute,
    /// Their shape: measured and modelled ports compared at the same total flux.
    Matched,
}

impl PortFlux {
    /// Whether the ports are compared at a common total flux.
    pub fn is_matched(self) -> bool {
        self == Self::Matched
    }
}

/// Scales `intensities` in place to the total `flux`; left as they are when they hold no light
/// (a zero or negative total, which no scale can bring to `flux`) or a non-finite total.
pub fn scale_to_flux(intensities: &mut [f64], flux: f64) {
    let total: f64 = intensities.iter().sum();
    if total > 0.0 && total.is_finite() {
        let scale = flux / total;
        for v in intensities {
            *v *= scale;
        }
    }
}

/// The model intensities `y` `[N]` and Jacobian `j` `[N x M]` (of `m` modes, row-major) made the
/// model's at the total `flux` (module doc), in place; left as they are when `y` holds no light
/// or a non-finite total.
pub fn match_jacobian_to_flux(y: &mut [f64], j: &mut [f64], m: usize, flux: f64) {
    let total: f64 = y.iter().sum();
    if !(total > 0.0 && total.is_finite()) {
        return;
    }
    let mut column_sums = vec![0.0; m];
    for row in j.chunks_exact(m) {
        for (s, v) in column_sums.iter_mut().zip(row) {
            *s += v;
        }
    }
    let scale = flux / total;
    for (yn, row) in y.iter_mut().zip(j.chunks_exact_mut(m)) {
        let share = *yn / total;
        for (v, s) in row.iter_mut().zip(&column_sums) {
            *v = scale * (*v - share * s);
        }
        *yn *= scale;
    }
}
