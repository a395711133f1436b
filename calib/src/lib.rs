//! `lantern-calib`: everything fitted from measurements: the linear reconstructor (push-pull
//! interaction matrix and its regularised inverse), the neural-network reconstructor with its
//! training on the paper's draw, the SVD fitting basis and the entrance basis, probe plans, the characterization of a
//! lantern's propagation matrix from intensity-only probes, and port photometry on camera frames
//! (FITS or `.npy`).

pub mod characterization;
pub mod entrance_basis;
pub mod error;
pub mod fits;
pub mod fitting_basis;
pub mod linear;
pub mod network_training;
pub mod neural_network;
pub mod paper_draw;
pub mod photometry;
pub mod probe_plan;
pub mod screen_comparison;
pub mod simulation;

pub use characterization::{Characterization, Method, NoiseModel, ProbeSet, SolveOptions, characterize};
pub use error::{CalibError, Result};
pub use lantern_model;
pub use linear::{LinearReconstructor, Regularisation};
pub use network_training::{EpochRecord, FrameSet, TrainingSettings, train_network};
pub use neural_network::NeuralReconstructor;
pub use paper_draw::{paper_draw, paper_draw_between, stream_seed, with_higher_order};
