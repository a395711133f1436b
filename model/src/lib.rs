//! `lantern-model`: optics (grids, apertures, Zernike bases, Fraunhofer propagation, PSF,
//! Strehl), step-index fibre LP modes, and the photonic-lantern forward model with exact
//! derivatives.

mod anderson;
pub mod aperture;
pub mod array_io;
mod atan2;
pub mod bpm;
pub mod bpm_basis;
pub mod bpm_extrapolation;
pub mod dense;
pub mod error;
pub mod fibre_modes;
pub mod fraunhofer;
pub mod gerchberg_saxton;
pub mod gradient_retrieval;
pub mod grid;
mod gs_kernels;
pub mod ideal_lantern;
pub mod injection;
pub mod input_basis;
pub mod lantern_geometry;
pub mod lantern_model;
pub mod lantern_optics;
pub mod model_comparison;
pub mod model_file;
pub mod port_flux;
pub mod port_kernels;
pub mod propagation;
pub mod psf;
pub mod reconstructor;
pub mod shot_noise;
pub mod simd;
pub mod sincos;
pub mod toml_errors;
pub mod transpose;
pub mod zernike;

pub use error::{ModelError, Result};
pub use grid::Grid;
pub use injection::Injection;
pub use lantern_model::{LanternModel, Workspace};
pub use lantern_optics::LanternOptics;
pub use num_complex::Complex64 as C64;
pub use port_flux::PortFlux;
pub use reconstructor::Reconstructor;
