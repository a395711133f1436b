//! One module a subcommand.

pub mod bench;
pub mod model;
