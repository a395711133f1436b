//! `lantern-design`: lantern design parameters, figures of merit and optimisers.
//!
//! A [`LanternDesign`] (entrance radii, rings of cores, indices, taper, injection f-number,
//! sensed modes) becomes a lantern model at a [`Fidelity`] level (the ideal lantern, a coarse or
//! the full BPM); [`figures_of_merit`] scores it (Cramer-Rao bound, condition number, range of
//! the gradient reconstructor, throughput); [`optimise`] searches a [`DesignSpace`] with argmin's
//! Nelder-Mead, particle swarm or L-BFGS, logging every evaluation; sweeps split into shards.

pub mod config;
pub mod design_space;
pub mod error;
pub mod evaluation_log;
pub mod fidelity;
pub mod figures_of_merit;
pub mod lantern_design;
pub mod level_agreement;
pub mod objective;
pub mod search;
pub mod study;
pub mod sweep;
pub mod tolerance;

pub use config::DesignConfig;
pub use design_space::{DesignSpace, FreeParameter, Parameter};
pub use error::{DesignError, Result};
pub use evaluation_log::{Evaluation, EvaluationLog};
pub use fidelity::Fidelity;
pub use figures_of_merit::{FiguresOfMerit, MeritSettings, figures_of_merit};
pub use lantern_calib;
pub use lantern_design::{LanternDesign, Ring, RingShape};
pub use level_agreement::spearman;
pub use objective::ObjectiveWeights;
pub use search::{Method, SearchResult, SearchSettings, minimise};
pub use study::{DesignStudy, Optimisation, optimise};
pub use sweep::{Shard, latin_hypercube, merge_shards};
pub use tolerance::{ToleranceBox, ToleranceCase, ToleranceReport, tolerance_study};
