//! One photon budget a frame split between the pyramid and the lantern, so that a low-flux
//! comparison of the multi-WFS loop with the pyramid alone is fair: the lantern's photons are
//! taken from the pyramid (a beam splitter), and the pyramid alone keeps them all.
//!
//! The budget is given by the lantern's photons `L` and its share `s` of the whole: the budget
//! is `B = L / s`, the pyramid gets `B (1 - s)` beside the lantern and `B` alone.

use serde::Serialize;

use crate::error::{Result, parameter_error, require_positive};

/// Photons a frame for each sensor, from the lantern's photons and its share of the budget.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PhotonBudget {
    /// Photons a frame into the lantern's focal plane.
    pub lantern_photons: f64,
    /// The lantern's fraction of the budget, in (0, 1).
    pub lantern_share: f64,
}

impl PhotonBudget {
    /// Checks the photons (> 0, finite) and the share (in (0, 1)).
    pub fn new(lantern_photons: f64, lantern_share: f64) -> Result<Self> {
        require_positive("lantern", "photons", lantern_photons, "photons per frame > 0")?;
        if !(lantern_share > 0.0 && lantern_share < 1.0) {
            return Err(parameter_error(
                "lantern",
                "photon_share",
                lantern_share,
                "a fraction in (0, 1) of the photon budget",
            ));
        }
        Ok(Self {
            lantern_photons,
            lantern_share,
        })
    }

    /// The whole budget a frame, `L / s`.
    pub fn total(&self) -> f64 {
        self.lantern_photons / self.lantern_share
    }

    /// The pyramid's photons a frame: the whole budget when it closes the loop alone, the rest
    /// after the lantern's share beside it.
    pub fn pyramid_photons(&self, beside_lantern: bool) -> f64 {
        if beside_lantern {
            self.total() * (1.0 - self.lantern_share)
        } else {
            self.total()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Beside the lantern the two sensors share the budget; alone the pyramid has all of it.
    #[test]
    fn the_sensors_split_one_budget() {
        let budget = PhotonBudget::new(200.0, 0.25).unwrap();
        assert_eq!(budget.total(), 800.0);
        assert_eq!(budget.pyramid_photons(true) + budget.lantern_photons, budget.total());
        assert_eq!(budget.pyramid_photons(false), 800.0);
        for share in [0.0, 1.0, -0.1, f64::NAN] {
            assert!(PhotonBudget::new(200.0, share).is_err(), "share {share}");
        }
        assert!(PhotonBudget::new(0.0, 0.5).is_err());
        assert!(PhotonBudget::new(f64::INFINITY, 0.5).is_err());
    }
}
