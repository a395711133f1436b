//! `lantern-calib`: everything fitted from measurements (interaction matrices and the linear
//! reconstructor, the SVD fitting basis, propagation-matrix characterization, the neural-network
//! reconstructor, port photometry). It builds on `lantern-model`; its parts arrive with the
//! reconstructor and characterization issues.

pub use lantern_model;
