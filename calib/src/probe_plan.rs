//! A probe plan: the modal commands to apply on the DM or SLM and each probe's fitting-basis
//! coordinates. The queries are the paper's random phase screens (seeded): isotropic random
//! directions over the probed modes, of an RMS drawn uniformly from a range (a fixed stroke when
//! the range is one value). A fitting basis is given as a lantern model whose "ports" are its
//! coordinates (`basis.npz` of a plan folder): the square basis's `G^-1 B`
//! ([`crate::fitting_basis`]) or the entrance basis ([`crate::entrance_basis`]).

use lantern_model::{C64, LanternModel, ModelError};
use rand::Rng;
use rand_distr::{Distribution, StandardNormal, Uniform};
use rayon::prelude::*;

use crate::error::Result;

/// Probe commands and their fields.
#[derive(Debug, Clone)]
pub struct ProbePlan {
    /// Fitting-basis elements `K`.
    pub elements: usize,
    pub n_modes: usize,
    /// Modal commands `[Q x M]`, radians per unit mode.
    pub commands: Vec<f64>,
    /// Fitting-basis coordinates `[Q x K]`.
    pub fields: Vec<C64>,
}

impl ProbePlan {
    /// The plan of `commands` `[Q x M]` in the basis whose coordinates `coordinates` gives as its
    /// port amplitudes. `origin` names the basis in errors.
    pub fn new(origin: &str, coordinates: &LanternModel, commands: Vec<f64>) -> Result<Self> {
        let m = coordinates.n_modes();
        if commands.is_empty() || commands.len() % m != 0 {
            return Err(ModelError::Shape {
                origin: origin.into(),
                array: "commands".into(),
                found: vec![commands.len()],
                expected: format!("[Q, {m}] (the basis's modes)"),
            }
            .into());
        }
        lantern_model::error::require_finite(origin, "commands", &commands)?;
        let fields = commands
            .par_chunks(m)
            .flat_map_iter(|c| {
                let mut ws = coordinates.workspace();
                coordinates.port_amplitudes_with(c, &mut ws).to_vec()
            })
            .collect();
        Ok(Self {
            elements: coordinates.n_ports(),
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

/// `count` query commands `[count x modes]`: isotropic random directions over the first `probed`
/// modes (the rest zero), of RMS uniform in `[min_rms_rad, max_rms_rad]`.
pub fn query_commands(
    count: usize,
    probed: usize,
    modes: usize,
    (min_rms_rad, max_rms_rad): (f64, f64),
    rng: &mut impl Rng,
) -> Result<Vec<f64>> {
    lantern_model::error::require_positive("stroke (rad RMS)", max_rms_rad)?;
    if !(min_rms_rad.is_finite() && (0.0..=max_rms_rad).contains(&min_rms_rad)) || probed == 0 || probed > modes {
        return Err(ModelError::Parameter {
            name: "smallest query RMS (rad)",
            value: min_rms_rad,
            expected: format!("in [0, {max_rms_rad}] rad, over 1..={modes} probed modes"),
        }
        .into());
    }
    let rms = Uniform::new_inclusive(min_rms_rad, max_rms_rad).expect("a valid range");
    let mut commands = Vec::with_capacity(count * modes);
    for _ in 0..count {
        let direction: Vec<f64> = (0..probed).map(|_| StandardNormal.sample(rng)).collect();
        let norm = direction.iter().map(|d| d * d).sum::<f64>().sqrt();
        let target = if min_rms_rad == max_rms_rad {
            max_rms_rad
        } else {
            rms.sample(rng)
        };
        commands.extend(direction.iter().map(|d| target * d / norm));
        commands.extend(std::iter::repeat_n(0.0, modes - probed));
    }
    Ok(commands)
}
