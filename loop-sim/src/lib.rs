//! `lantern-loop`: turbulence, DM, modulated pyramid WFS, temporal filters and the multi-WFS
//! closed loop, on top of `lantern-model` and `lantern-calib`; its parts arrive with the
//! closed-loop issue.

pub use lantern_calib;
