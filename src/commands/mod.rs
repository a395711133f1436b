//! One module a subcommand.

pub mod analyze;
pub mod bench;
pub mod bpm;
pub mod calib;
pub mod closed_loop;
pub mod design;
pub mod design_levels;
pub mod design_tolerance;
pub mod loop_matrix;
pub mod model;
pub mod nn;
pub mod ports;
pub mod recon;
