//! The pyramid's reference for the lantern path's offset: what the pyramid reads, in the modes
//! the lantern does not sense, of the DM shape that corrects the NCPA.
//!
//! In a multi-WFS configuration the lantern path adds `o = g (H(p) + L(l) - p)` to the sensed
//! modes' error ([`crate::closed_loop`]); at rest the DM holds the NCPA's correction, which the
//! pyramid, blind to the NCPA, sees as a static residual. Its reading of that residual does not
//! stay in the sensed modes: the modulated pyramid is not linear over the tenths of a radian of
//! an NCPA, and its pupil images sample the shape coarsely, so it also reads `c(o)`, the part of
//! `R s(-Z o)` on the other modes (`R` its reconstructor, `s` its signal, `Z` the DM). There the
//! pyramid is the only sensor, so the integrator writes `-c` onto the DM; the light that shape
//! scatters, the lantern reads as more of its own modes, and the two sensors pull the DM along a
//! direction that neither restores, bounded only by the integrator's leak. On the paper's 400-mode
//! DM this costs most of what correcting the NCPA gains
//! (`the_pyramids_reference_for_the_lanterns_offset_stops_the_drift_of_the_400_mode_dm`).
//!
//! A real system gives its pyramid reference slopes for the NCPA correction it applies; this is
//! the same in the modal domain: the other modes' error becomes `p - c(o)`, with `c` evaluated
//! through the pyramid's optics (the DM shape of `-o` alone, no turbulence) every `period` frames
//! and held between, off the real-time path (a background refresh of the reference). The sensed
//! modes keep the paper's `H(p) + L(l)`: at rest the lantern alone sets them.

use num_complex::Complex64 as C64;

use crate::modal_dm::ModalDm;
use crate::pupil::Pupil;
use crate::pyramid::ModulatedPyramid;
use crate::pyramid_calibration::PyramidReconstructor;

/// The cross-talk `c(o)` of the pyramid's reading of the lantern path's offset, refreshed every
/// `period` frames.
#[derive(Debug, Clone)]
pub struct PyramidReference {
    period: usize,
    frames: usize,
    /// `c(o_ref)` over every DM mode, zero on the sensed ones (and everywhere until the first
    /// refresh).
    crosstalk: Vec<f64>,
    commands: Vec<f64>,
    phase: Vec<f64>,
    field: Vec<C64>,
}

impl PyramidReference {
    /// A reference over `dm_modes` DM modes on `pixels` pupil pixels, refreshed every `period`
    /// frames (0: never, `c = 0`: the paper's complementary filters alone).
    pub fn new(period: usize, dm_modes: usize, pixels: usize) -> Self {
        Self {
            period,
            frames: 0,
            crosstalk: vec![0.0; dm_modes],
            commands: vec![0.0; dm_modes],
            phase: vec![0.0; pixels],
            field: vec![C64::default(); pixels],
        }
    }

    /// Whether the reference is refreshed at all.
    pub fn active(&self) -> bool {
        self.period > 0
    }

    /// Advances one frame of the lantern loop; true when this frame refreshes the reference: the
    /// first, and every `period`-th after.
    pub fn advance(&mut self) -> bool {
        let due = self.active() && self.frames % self.period == 0;
        self.frames += 1;
        due
    }

    /// Evaluates `c(o)`, the pyramid's reading of the DM shape `-o` on the `sensed` DM modes,
    /// off those modes.
    pub fn refresh(
        &mut self,
        optics: (&Pupil, &ModalDm, &ModulatedPyramid, &PyramidReconstructor),
        sensed: &[usize],
        offset: &[f64],
    ) {
        let (pupil, dm, pyramid, reconstructor) = optics;
        self.commands.fill(0.0);
        for (&j, &o) in sensed.iter().zip(offset) {
            self.commands[j] = -o;
        }
        dm.phase_into(&self.commands, &mut self.phase);
        pupil.field_into(&self.phase, &mut self.field);
        self.crosstalk = reconstructor.reconstruct(&pyramid.signal(&self.field));
        for &j in sensed {
            self.crosstalk[j] = 0.0;
        }
    }

    /// `c(o_ref)` over every DM mode, to subtract from the error.
    pub fn crosstalk(&self) -> &[f64] {
        &self.crosstalk
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn it_refreshes_on_the_first_frame_and_every_period_after() {
        let mut every_three = PyramidReference::new(3, 4, 4);
        let due: Vec<bool> = (0..7).map(|_| every_three.advance()).collect();
        assert_eq!(due, [true, false, false, true, false, false, true]);
        let mut never = PyramidReference::new(0, 4, 4);
        assert!(!never.active());
        assert!((0..5).all(|_| !never.advance()));
        assert!(never.crosstalk().iter().all(|&c| c == 0.0));
    }
}
