//! `lantern-loop`: turbulence, DM, modulated pyramid WFS, temporal filters and the multi-WFS
//! closed loop, on top of `lantern-model` and `lantern-calib`.

pub mod error;

pub use error::{LoopError, Result};
pub use lantern_calib;
