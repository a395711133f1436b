//! `lantern-calib`: everything fitted from measurements: the linear reconstructor (push-pull
//! interaction matrix and its regularised inverse) and the neural-network reconstructor with its
//! training on the paper's draw. Characterization, the SVD fitting basis and port photometry
//! arrive with their issues.

pub mod linear;
pub mod network_training;
pub mod neural_network;
pub mod paper_draw;

pub use lantern_model;
pub use linear::{LinearReconstructor, Regularisation};
pub use network_training::{EpochRecord, FrameSet, TrainingSettings, train_network};
pub use neural_network::NeuralReconstructor;
pub use paper_draw::paper_draw;
