//! Probe data for characterization: fitting-basis fields `f_j` `[Q x N]` and the port
//! intensities they produced, `y_jp = |sum_k A_pk f_jk|^2` `[Q x N]` (the paper's section 3.4).

use lantern_model::{C64, ModelError};

use crate::error::{CalibError, Result};

/// Validated probe fields and intensities.
#[derive(Debug, Clone)]
pub struct ProbeSet {
    n: usize,
    fields: Vec<C64>,
    intensities: Vec<f64>,
}

impl ProbeSet {
    /// Checks shapes (`fields` `[Q, N]`, `intensities` `[Q, N]`), finiteness and `Q >= N^2`, the
    /// number of real unknowns of one port. `origin` names the data in errors.
    pub fn new(origin: &str, n: usize, fields: Vec<C64>, intensities: Vec<f64>) -> Result<Self> {
        let shape_error = |array: &str, len: usize, expected: String| ModelError::Shape {
            origin: origin.into(),
            array: array.into(),
            found: vec![len],
            expected,
        };
        if n == 0 || fields.is_empty() || fields.len() % n != 0 {
            return Err(shape_error("fields", fields.len(), format!("[Q, {n}] with Q >= 1")).into());
        }
        let q = fields.len() / n;
        if intensities.len() != q * n {
            return Err(shape_error("intensities", intensities.len(), format!("[{q}, {n}] like the fields")).into());
        }
        if let Some(index) = fields.iter().position(|z| !(z.re.is_finite() && z.im.is_finite())) {
            return Err(non_finite(origin, "fields", index));
        }
        if let Some(index) = intensities.iter().position(|v| !v.is_finite()) {
            return Err(non_finite(origin, "intensities", index));
        }
        if q < n * n {
            return Err(CalibError::TooFewProbes {
                origin: origin.into(),
                probes: q,
                ports: n,
                needed: n * n,
            });
        }
        Ok(Self { n, fields, intensities })
    }

    /// Number of ports and of fitting-basis elements, `N`.
    pub fn n(&self) -> usize {
        self.n
    }

    /// Number of probes `Q`.
    pub fn len(&self) -> usize {
        self.fields.len() / self.n
    }

    /// Whether there are no probes (never, once validated).
    pub fn is_empty(&self) -> bool {
        self.fields.is_empty()
    }

    /// Fitting-basis coordinates of probe `j`.
    pub fn field(&self, j: usize) -> &[C64] {
        &self.fields[j * self.n..(j + 1) * self.n]
    }

    /// All fields `[Q x N]`.
    pub fn fields(&self) -> &[C64] {
        &self.fields
    }

    /// Intensities of port `p` over all probes.
    pub fn port(&self, p: usize) -> Vec<f64> {
        self.intensities.iter().skip(p).step_by(self.n).copied().collect()
    }

    /// All intensities `[Q x N]`.
    pub fn intensities(&self) -> &[f64] {
        &self.intensities
    }

    /// For each basis element `k`, the first probe whose field lies along `e_k` alone (all but
    /// `1e-12` of its power), as the paper's basis probes do.
    pub fn basis_probes(&self, origin: &str) -> Result<Vec<usize>> {
        (0..self.n)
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

fn non_finite(origin: &str, array: &str, index: usize) -> CalibError {
    ModelError::NonFinite {
        origin: origin.into(),
        array: array.into(),
        index,
    }
    .into()
}
