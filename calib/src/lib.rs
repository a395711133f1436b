//! `lantern-calib`: everything fitted from measurements. So far the linear reconstructor
//! (push-pull interaction matrix and its regularised inverse); characterization, the SVD fitting
//! basis, the neural network and port photometry arrive with their issues.

pub mod linear;

pub use lantern_model;
pub use linear::{LinearReconstructor, Regularisation};
