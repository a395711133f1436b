//! `lantern-design`: lantern design parameters, figures of merit and optimisers, on top of
//! `lantern-model` and `lantern-calib`; its parts arrive with the design issue.

pub use lantern_calib;
