//! The flux guard: the lantern path must not lower the light the lantern couples.
//!
//! The lantern sits where the science PSF is measured, and its coupled flux (its ports' total
//! over the unaberrated model's) follows the PSF core's Strehl. A lantern whose reading is biased
//! by what its model cannot describe (a halo on its core that the DM leaves) drives the loop to a
//! DM shape that couples less than the pyramid's own; neither the range nor the misfit guard sees
//! that bias, but the flux does. The guard averages the coupled flux over the
//! [`FLUX_WINDOW_FRAMES`] frames before the lantern loop closes (the pyramid alone) and, once the
//! lantern loop has run that long, keeps an exponential average of the same length; when that
//! falls below `1 - drop_max` of the reference, the lantern is ignored for the rest of the run.
//! A pyramid loop whose own Strehl falls over the run (the paper's 400-mode DM drifts at the
//! pupil's rim, docs/closed-loop.md) trips it too, and the loop handed to the pyramid can then
//! end below the pyramid alone's. It is blind to what lowers
//! the Strehl more than the coupled flux: a multimode lantern accepts light within a few
//! lambda/D, so small low-order errors (photon noise fitted by a reconstructor, say) cost the
//! PSF's peak much more than the ports' total.

/// Frames of the reference average and of the running average's memory.
pub const FLUX_WINDOW_FRAMES: usize = 50;

/// State of the flux guard over one run.
#[derive(Debug, Clone)]
pub struct FluxGuard {
    drop_max: f64,
    reference_sum: f64,
    reference_frames: usize,
    average: f64,
    lantern_frames: usize,
    tripped_at: Option<usize>,
}

impl FluxGuard {
    /// A guard that trips when the coupled flux falls by more than `drop_max` (a fraction;
    /// infinite: never).
    pub fn new(drop_max: f64) -> Self {
        Self {
            drop_max,
            reference_sum: 0.0,
            reference_frames: 0,
            average: 0.0,
            lantern_frames: 0,
            tripped_at: None,
        }
    }

    /// A frame of the pyramid alone, before the lantern loop closes.
    pub fn observe_reference(&mut self, coupled: f64) {
        self.reference_sum += coupled;
        self.reference_frames += 1;
    }

    /// A frame of the lantern loop at `frame` with the lantern's `coupled` flux; whether the
    /// lantern may still be trusted.
    pub fn allows(&mut self, frame: usize, coupled: f64) -> bool {
        if self.tripped_at.is_some() {
            return false;
        }
        if self.reference_frames == 0 || !self.drop_max.is_finite() {
            return true;
        }
        let reference = self.reference_sum / self.reference_frames as f64;
        if self.lantern_frames == 0 {
            self.average = reference;
        }
        self.lantern_frames += 1;
        self.average += (coupled - self.average) / FLUX_WINDOW_FRAMES as f64;
        if self.lantern_frames >= FLUX_WINDOW_FRAMES && self.average < (1.0 - self.drop_max) * reference {
            self.tripped_at = Some(frame);
            return false;
        }
        true
    }

    /// The frame at which the guard tripped, if it did.
    pub fn tripped_at(&self) -> Option<usize> {
        self.tripped_at
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A guard whose reference is a coupled flux of 1, then `lantern` frames at `coupled`; the
    /// lantern frame (counted from 1) at which it trips.
    fn trips_after(drop_max: f64, coupled: f64, lantern: usize) -> Option<usize> {
        let mut guard = FluxGuard::new(drop_max);
        (0..FLUX_WINDOW_FRAMES).for_each(|_| guard.observe_reference(1.0));
        let first = (1..=lantern).find(|&k| !guard.allows(k, coupled));
        assert_eq!(guard.tripped_at(), first);
        first
    }

    /// The running average from 1 towards `c` is `c + (1 - c) r^k` with `r = 1 - 1/50`: it falls
    /// below 0.95 at `k > ln((0.95 - c) / (1 - c)) / ln r`, and never before the 50th frame.
    #[test]
    fn trips_when_the_running_average_falls_below_the_threshold() {
        let r: f64 = 1.0 - 1.0 / FLUX_WINDOW_FRAMES as f64;
        let expected = ((0.95f64 - 0.94) / (1.0 - 0.94)).ln() / r.ln();
        assert_eq!(trips_after(0.05, 0.94, 1000), Some(expected.ceil() as usize));
        assert_eq!(expected.ceil() as usize, 89);
        // Fast falls wait for a full window; small ones and an infinite limit never trip.
        assert_eq!(trips_after(0.05, 0.5, 1000), Some(FLUX_WINDOW_FRAMES));
        assert_eq!(trips_after(0.05, 0.96, 5000), None);
        assert_eq!(trips_after(f64::INFINITY, 0.1, 1000), None);
    }

    #[test]
    fn once_tripped_the_lantern_stays_ignored() {
        let mut guard = FluxGuard::new(0.05);
        guard.observe_reference(1.0);
        let trip = (1..=200).find(|&k| !guard.allows(k, 0.5)).unwrap();
        assert!(!guard.allows(trip + 1, 1.0) && !guard.allows(trip + 2, 2.0));
        assert_eq!(guard.tripped_at(), Some(trip));
    }

    #[test]
    fn without_a_reference_it_never_trips() {
        let mut guard = FluxGuard::new(0.05);
        assert!((1..=500).all(|k| guard.allows(k, 0.01)));
    }
}
