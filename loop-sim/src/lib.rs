//! `lantern-loop`: the paper's multi-WFS single-conjugate AO loop. Frozen-flow turbulence
//! ([`turbulence`]), a modal DM ([`modal_dm`]), a modulated pyramid ([`pyramid`]) and its
//! reconstructor ([`pyramid_calibration`]), the photonic lantern as a second sensor
//! ([`lantern_wfs`]) and the photon budget they share ([`photon_budget`]), the complementary temporal filters ([`temporal_filter`]), a leaky
//! integrator ([`integrator`]), the real-time path's latency ([`latency`]), the Strehl ratio ([`science`]), the loop itself
//! ([`closed_loop`]) and its TOML scenario ([`scenario`]).

pub mod closed_loop;
pub mod error;
pub mod flux_guard;
pub mod integrator;
pub mod lantern_wfs;
pub mod latency;
pub mod modal_dm;
pub mod photon_budget;
pub mod pupil;
pub mod pyramid;
pub mod pyramid_calibration;
pub mod pyramid_reference;
pub mod scenario;
pub mod science;
pub mod temporal_filter;
pub mod turbulence;
pub mod von_karman;

pub use closed_loop::{
    AoSystem, Configuration, ControlSpec, DRIFT_WINDOW_FRAMES, FrameView, GuardFrames, LoopRun, StageTimes,
    eventual_frames, eventual_strehl, strehl_drift,
};
pub use error::{LoopError, Result};
pub use lantern_calib;
pub use latency::Latency;
pub use photon_budget::PhotonBudget;
pub use scenario::{GradientStart, Scenario};
