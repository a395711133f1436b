//! Probe data for characterization: fitting-basis fields `f_j` `[Q x K]` and the port
//! intensities they produced, `y_jp = |sum_k A_pk f_jk|^2` `[Q x N]` (the paper's section 3.4,
//! with `K` fitting-basis elements for `N` ports; the paper's `K = N`).

use faer::Mat;
use lantern_model::{C64, ModelError};

use crate::error::{CalibError, Result};

/// Validated probe fields and intensities.
#[derive(Debug, Clone)]
pub struct ProbeSet {
    ports: usize,
    elements: usize,
    fields: Vec<C64>,
    intensities: Vec<f64>,
}

impl ProbeSet {
    /// Checks shapes (`fields` `[Q, K]`, `intensities` `[Q, N]`), finiteness, `Q >= 2K` (the real
    /// unknowns of one port's row; its phase is unobservable, so `2K - 1` is the least, and the
    /// starting solvers need more) and that the fields span the `K` elements. `origin` names the
    /// data in errors.
    pub fn new(origin: &str, ports: usize, elements: usize, fields: Vec<C64>, intensities: Vec<f64>) -> Result<Self> {
        let shape_error = |array: &str, len: usize, expected: String| ModelError::Shape {
            origin: origin.into(),
            array: array.into(),
            found: vec![len],
            expected,
        };
        if elements == 0 || fields.is_empty() || fields.len() % elements != 0 {
            return Err(shape_error("fields", fields.len(), format!("[Q, {elements}] with Q >= 1")).into());
        }
        let q = fields.len() / elements;
        if ports == 0 || intensities.len() != q * ports {
            return Err(shape_error(
                "intensities",
                intensities.len(),
                format!("[{q}, {ports}] (as many probes as the fields)"),
            )
            .into());
        }
        if let Some(index) = fields.iter().position(|z| !(z.re.is_finite() && z.im.is_finite())) {
            return Err(non_finite(origin, "fields", index));
        }
        if let Some(index) = intensities.iter().position(|v| !v.is_finite()) {
            return Err(non_finite(origin, "intensities", index));
        }
        if q < 2 * elements {
            return Err(CalibError::TooFewProbes {
                origin: origin.into(),
                probes: q,
                elements,
                needed: 2 * elements,
                why: "the 2K reals of a row".into(),
            });
        }
        require_spanning_fields(origin, &fields, elements)?;
        Ok(Self {
            ports,
            elements,
            fields,
            intensities,
        })
    }

    /// Number of ports `N`.
    pub fn ports(&self) -> usize {
        self.ports
    }

    /// Number of fitting-basis elements `K`.
    pub fn elements(&self) -> usize {
        self.elements
    }

    /// Number of probes `Q`.
    pub fn len(&self) -> usize {
        self.fields.len() / self.elements
    }

    /// Whether there are no probes (never, once validated).
    pub fn is_empty(&self) -> bool {
        self.fields.is_empty()
    }

    /// Fitting-basis coordinates of probe `j`.
    pub fn field(&self, j: usize) -> &[C64] {
        &self.fields[j * self.elements..(j + 1) * self.elements]
    }

    /// All fields `[Q x K]`.
    pub fn fields(&self) -> &[C64] {
        &self.fields
    }

    /// Intensities of port `p` over all probes.
    pub fn port(&self, p: usize) -> Vec<f64> {
        self.intensities.iter().skip(p).step_by(self.ports).copied().collect()
    }

    /// All intensities `[Q x N]`.
    pub fn intensities(&self) -> &[f64] {
        &self.intensities
    }

    /// For each basis element `k`, the first probe whose field lies along `e_k` alone (all but
    /// `1e-12` of its power), as the paper's basis probes do.
    pub fn basis_probes(&self, origin: &str) -> Result<Vec<usize>> {
        (0..self.elements)
            .map(|k| {
                (0..self.len())
                    .find(|&j| {
                        let f = self.field(j);
                        let total: f64 = f.iter().map(|z| z.norm_sqr()).sum();
                        total > 0.0 && f[k].norm_sqr() >= (1.0 - 1e-12) * total
                    })
                    .ok_or(CalibError::MissingBasisProbe {
                        origin: origin.into(),
                        element: k,
                    })
            })
            .collect()
    }
}

/// Refuses fields that do not span the `K` elements (smallest singular value at most `1e-10` of
/// the largest): a row's elements along the missing directions would be undetermined.
fn require_spanning_fields(origin: &str, fields: &[C64], elements: usize) -> Result<()> {
    let q = fields.len() / elements;
    let matrix = Mat::<C64>::from_fn(q, elements, |j, k| fields[j * elements + k]);
    let singular = matrix
        .singular_values()
        .map_err(|e| CalibError::Solver(format!("{origin}: singular values of the probe fields: {e:?}")))?;
    let largest = singular.iter().copied().fold(0.0, f64::max);
    let smallest = singular.iter().copied().fold(f64::INFINITY, f64::min);
    let ratio = smallest / largest;
    if ratio.is_nan() || ratio <= 1e-10 {
        return Err(CalibError::RankDeficient {
            origin: origin.into(),
            what: format!("the probe fields (they span fewer than the {elements} fitting-basis elements)"),
            ratio,
        });
    }
    Ok(())
}

fn non_finite(origin: &str, array: &str, index: usize) -> CalibError {
    ModelError::NonFinite {
        origin: origin.into(),
        array: array.into(),
        index,
    }
    .into()
}
