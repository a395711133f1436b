//! One module a subcommand.

pub mod bench;
pub mod bpm;
pub mod model;
