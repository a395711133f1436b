//! The entrance fitting basis: a basis of the focal fields a bench lantern can respond to, made
//! from the optics before the lantern (known, as in the paper) and the entrance's nominal
//! geometry, never from a model of the lantern itself.
//!
//! A port's amplitude is a linear map of the focal field, `v_p = <b_p, E>`, and each port accepts
//! a field `b_p` that lies nearly in the span of the entrance's guided modes (Lin et al. 2022):
//! every guided LP mode of the multimode entrance (23 for the paper's V = 9.37), not the `N` a
//! model keeps. What a real lantern's `b_p` holds beyond them (radiation, the modes' departures
//! from the nominal fibre's) is reached only through the probes' own fields: the basis adds the
//! `E` leading principal components of the probes' focal fields with their guided part removed,
//! inside the acceptance disk (the entrance and one resolution element `lambda F` around it), made
//! orthogonal to the guided modes. With `K = guided + E` elements the propagation matrix is
//! `N x K` (the paper's characterization, [`crate::characterization`], generalised).
//!
//! The basis is held as a lantern model whose `K` "ports" are the coordinates `<e_k, F u>` of a
//! pupil field `u` ([`crate::probe_plan`]).

use faer::Mat;
use lantern_model::ideal_lantern::IdealLanternSpec;
use lantern_model::input_basis::InputBasis;
use lantern_model::propagation::identity;
use lantern_model::{C64, Injection, LanternModel, LanternOptics, ModelError};
use rayon::prelude::*;

use crate::error::{CalibError, Result};

/// Principal components beyond the guided modes by default.
pub const DEFAULT_EXTRA_ELEMENTS: usize = 27;

/// What the basis is made of.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EntranceBasisSpec {
    /// The entrance's nominal geometry and the focal window.
    pub entrance: IdealLanternSpec,
    /// Principal components beyond the guided modes, `E`.
    pub extra_elements: usize,
}

impl Default for EntranceBasisSpec {
    /// The paper's entrance; 27 components beyond its 23 guided modes (`K = 50`). Measured on the
    /// paper's beam-propagated lantern (dz = 25 um) from a plan on the ideal one, 2 N^2 probes,
    /// 0.1 % read noise: the median relative intensity error on new screens is 7.6e-4 with the
    /// guided modes alone, 5.5e-4 with 12 components, 3.9e-4 with 27 and 4.2e-4 with 40 (docs/characterization.md,
    /// "Characterization of a lantern the model does not know").
    fn default() -> Self {
        Self {
            entrance: IdealLanternSpec::default(),
            extra_elements: DEFAULT_EXTRA_ELEMENTS,
        }
    }
}

/// A built entrance basis.
#[derive(Debug, Clone)]
pub struct EntranceBasis {
    /// Guided modes of the entrance, the first elements.
    pub guided: usize,
    /// One label an element: the LP modes, then `PC 1`, `PC 2`, ...
    pub labels: Vec<String>,
    /// Singular values of the probes' focal fields beyond the guided modes (inside the acceptance
    /// disk), relative to the largest: how much each added component holds.
    pub residual_singular_values: Vec<f64>,
    /// The coordinates model: its `K` port amplitudes are a pupil field's basis coordinates.
    pub coordinates: LanternModel,
}

impl EntranceBasis {
    /// The basis for probes `commands` `[Q x M]` through the optics of `model` (its pupil, its
    /// modes, its wavelength) imaged at `f_number` onto the entrance. `model`'s lantern is not
    /// used; its modes must be the Zernikes Noll 2..M+1 on its pupil, as `lantern model build`
    /// makes them, for the focal fields to be the model's. `origin` names the model in errors.
    pub fn new(
        origin: &str,
        model: &LanternModel,
        f_number: f64,
        spec: EntranceBasisSpec,
        commands: &[f64],
    ) -> Result<Self> {
        let m = model.n_modes();
        if commands.is_empty() || commands.len() % m != 0 {
            return Err(ModelError::Shape {
                origin: origin.into(),
                array: "commands".into(),
                found: vec![commands.len()],
                expected: format!("[Q, {m}] (the model's modes)"),
            }
            .into());
        }
        let wavelength_m = model.wavelength_m().ok_or_else(|| {
            ModelError::Physics(format!(
                "{origin}: the entrance basis needs the model's wavelength_m (the optics before the lantern)"
            ))
        })?;
        let injection = Injection {
            pupil_pixels: model.pupil_pixels(),
            f_number,
            wavelength_m,
            ..Injection::default()
        };
        let nolls: Vec<usize> = (2..2 + m).collect();
        let guided = guided_modes(&spec.entrance, wavelength_m * 1e6)?;
        let k_guided = guided.len();
        let optics = LanternOptics::new(injection, &nolls, guided.clone(), identity(k_guided))?;
        require_same_optics(origin, &optics, model)?;
        let q = commands.len() / m;
        let k = k_guided + spec.extra_elements;
        if q < 2 * k {
            return Err(CalibError::TooFewProbes {
                origin: origin.into(),
                probes: q,
                elements: k,
                needed: 2 * k,
                why: "the 2K reals of a row".into(),
            });
        }
        let mut labels = guided.labels.clone();
        let mut fields = guided.fields.clone();
        let mut residual_singular_values = Vec::new();
        if spec.extra_elements > 0 {
            let (extras, values) = principal_residuals(&optics, &spec.entrance, commands, spec.extra_elements)?;
            labels.extend(extras.labels.iter().cloned());
            fields.extend(extras.fields.iter().copied());
            residual_singular_values = values;
        }
        let basis = InputBasis::new(guided.grid.clone(), fields, labels.clone())?;
        let coordinates = LanternOptics::new(injection, &nolls, basis, identity(k))?.collapse()?;
        Ok(Self {
            guided: k_guided,
            labels,
            residual_singular_values,
            coordinates,
        })
    }

    /// Number of elements `K`.
    pub fn len(&self) -> usize {
        self.labels.len()
    }

    /// Never empty once built.
    pub fn is_empty(&self) -> bool {
        self.labels.is_empty()
    }
}

/// Refuses a model whose pupil or modes the optics do not reproduce.
fn require_same_optics(origin: &str, optics: &LanternOptics, model: &LanternModel) -> Result<()> {
    let close = |a: &[f64], b: &[f64]| a.len() == b.len() && a.iter().zip(b).all(|(x, y)| (x - y).abs() <= 1e-9);
    if !close(&optics.pupil_amplitude, model.pupil_amplitude()) || !close(&optics.modes.values, model.modes()) {
        return Err(ModelError::Physics(format!(
            "{origin}: its pupil or modes are not the circular pupil and the Zernikes Noll 2..{} that `lantern model build` makes; \
             the entrance basis computes the focal fields of those",
            model.n_modes() + 1
        ))
        .into());
    }
    Ok(())
}

/// Every guided LP mode of the nominal entrance at `wavelength_um`, orthonormal on its window.
fn guided_modes(entrance: &IdealLanternSpec, wavelength_um: f64) -> Result<InputBasis> {
    let fibre = entrance.entrance(wavelength_um);
    let modes = fibre.guided_modes()?;
    let grid = entrance.window();
    let fields = modes
        .iter()
        .flat_map(|mode| {
            fibre
                .sample(mode, &grid, 0.0, 0.0)
                .into_iter()
                .map(|v| C64::new(v, 0.0))
        })
        .collect();
    let labels = modes.iter().map(|m| m.label()).collect();
    Ok(InputBasis::new(grid, fields, labels)?.orthonormalised()?)
}

/// The `extra` leading principal components of the probes' focal fields with their guided part
/// (`optics.basis`) removed, inside the acceptance disk, then made orthogonal to the guided modes
/// and orthonormal; with their singular values relative to the largest.
fn principal_residuals(
    optics: &LanternOptics,
    entrance: &IdealLanternSpec,
    commands: &[f64],
    extra: usize,
) -> Result<(InputBasis, Vec<f64>)> {
    let guided = &optics.basis;
    let grid = &guided.grid;
    let radius = entrance.entrance_radius_um + optics.injection.lambda_f_number_um();
    let inside: Vec<usize> = (0..grid.len())
        .filter(|&i| grid.x(i % grid.nx).hypot(grid.y(i / grid.nx)) < radius)
        .collect();
    let m = optics.modes.len();
    let residuals: Vec<Vec<C64>> = commands
        .par_chunks(m)
        .map(|c| {
            let e = optics.focal_field(c);
            let guided_part = guided.synthesize(&guided.project(&e));
            inside.iter().map(|&i| e[i] - guided_part[i]).collect()
        })
        .collect();
    if extra > inside.len().min(residuals.len()) {
        return Err(ModelError::Parameter {
            name: "extra elements",
            value: extra as f64,
            expected: format!(
                "at most the {} pixels of the acceptance disk and the {} probes",
                inside.len(),
                residuals.len()
            ),
        }
        .into());
    }
    let matrix = Mat::<C64>::from_fn(inside.len(), residuals.len(), |i, j| residuals[j][i]);
    let svd = matrix
        .thin_svd()
        .map_err(|e| CalibError::Solver(format!("SVD of the probes' focal residuals: {e:?}")))?;
    let (u, s) = (svd.U(), svd.S());
    let largest = s[0].re.max(f64::MIN_POSITIVE);
    let values: Vec<f64> = (0..extra).map(|c| s[c].re / largest).collect();
    let mut fields = vec![C64::default(); extra * grid.len()];
    for c in 0..extra {
        let field = &mut fields[c * grid.len()..(c + 1) * grid.len()];
        for (row, &i) in inside.iter().enumerate() {
            field[i] = u[(row, c)];
        }
        let overlap = guided.project(field);
        for (f, g) in field.iter_mut().zip(guided.synthesize(&overlap)) {
            *f -= g;
        }
    }
    let labels = (1..=extra).map(|c| format!("PC {c}")).collect();
    let components = InputBasis::new(grid.clone(), fields, labels)?.orthonormalised()?;
    Ok((components, values))
}
