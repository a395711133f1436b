//! A probe plan: the `N` basis probes of the [`FittingBasis`], then `Q - N` query screens of a
//! set RMS stroke in random directions over the modes Noll 2..N (the paper's "query" phase
//! screens, seeded); for each probe the modal command to apply on the DM or SLM and its
//! fitting-basis coordinates.

use lantern_model::{C64, LanternModel, ModelError};
use rand::SeedableRng;
use rand::rngs::StdRng;
use rand_distr::{Distribution, StandardNormal};
use rayon::prelude::*;

use crate::error::{CalibError, Result};
use crate::fitting_basis::FittingBasis;

/// Probe commands and their fields.
#[derive(Debug, Clone)]
pub struct ProbePlan {
    pub n: usize,
    pub n_modes: usize,
    /// Modal commands `[Q x M]`, radians per unit mode.
    pub commands: Vec<f64>,
    /// Fitting-basis coordinates `[Q x N]`.
    pub fields: Vec<C64>,
}

impl ProbePlan {
    /// `probes` probes in all (at least `N^2`), queries of `stroke_rad` RMS, drawn from `seed`.
    pub fn new(
        origin: &str,
        model: &LanternModel,
        basis: &FittingBasis,
        probes: usize,
        stroke_rad: f64,
        seed: u64,
    ) -> Result<Self> {
        lantern_model::error::require_positive("stroke (rad RMS)", stroke_rad)?;
        let (n, m) = (basis.len(), basis.n_modes());
        if model.n_ports() != n || model.n_modes() != m {
            return Err(ModelError::Shape {
                origin: origin.into(),
                array: "modes".into(),
                found: vec![model.n_modes()],
                expected: format!("[{m}] modes and {n} ports like the fitting basis"),
            }
            .into());
        }
        if probes < n * n {
            return Err(CalibError::TooFewProbes {
                origin: origin.into(),
                probes,
                ports: n,
                needed: n * n,
            });
        }
        let mut rng = StdRng::seed_from_u64(seed);
        let mut commands = basis.commands.clone();
        for _ in n..probes {
            let direction: Vec<f64> = (0..n - 1).map(|_| StandardNormal.sample(&mut rng)).collect();
            let norm = direction.iter().map(|d| d * d).sum::<f64>().sqrt();
            commands.extend(direction.iter().map(|d| stroke_rad * d / norm));
            commands.extend(std::iter::repeat_n(0.0, m - (n - 1)));
        }
        let fields = commands
            .par_chunks(m)
            .flat_map_iter(|c| basis.coordinates(model, c))
            .collect();
        Ok(Self {
            n,
            n_modes: m,
            commands,
            fields,
        })
    }

    /// Number of probes `Q`.
    pub fn len(&self) -> usize {
        self.commands.len() / self.n_modes
    }

    /// Never empty once built.
    pub fn is_empty(&self) -> bool {
        self.commands.is_empty()
    }
}
