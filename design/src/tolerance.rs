//! Fabrication and alignment tolerances: how a design's figures hold when the lantern that is
//! built, and the beam injected into it, differ from the drawing. A [`ToleranceBox`] bounds four
//! errors (taper length and core radius as fractions, the outer ring's rotation in degrees, the
//! injection f-number as a fraction); its [`cases`](ToleranceBox::cases) are each error alone at
//! both ends of its range and seeded joint draws, uniform in the box. The same cases serve the
//! tolerance study of a finished design and the tolerance-averaged objective of a robust search
//! (common random numbers: every candidate sees the same draws).

use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};
use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::error::{DesignError, Result};
use crate::fidelity::Fidelity;
use crate::figures_of_merit::FiguresOfMerit;
use crate::lantern_design::LanternDesign;
use crate::study::DesignStudy;

/// The errors a built lantern may have, each within `+-` its value; the config's `[tolerance]`
/// table. The defaults are a fibre draw's and a bench alignment's: taper length 1 %, core radius
/// 2 %, outer ring 0.5 deg, f-number 2 %.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ToleranceBox {
    /// Taper length error, a fraction of the length.
    pub length_fraction: f64,
    /// Error of every core's radius, a fraction (the cores of one draw share it).
    pub core_radius_fraction: f64,
    /// Rotation of the outermost ring about the axis, degrees.
    pub outer_ring_deg: f64,
    /// Error of the injected beam's f-number, a fraction.
    pub f_number_fraction: f64,
    /// Joint draws, uniform in the box.
    pub joint_draws: usize,
    pub seed: u64,
    /// Search on the mean objective over the nominal design and the first `robust_draws` joint
    /// draws instead of the nominal design's objective (0: the nominal objective). Each
    /// evaluation then costs `1 + robust_draws` models.
    pub robust_draws: usize,
    /// A design whose CRB gain over the reference falls below this anywhere in the box is
    /// reported fragile.
    pub min_gain: f64,
}

impl Default for ToleranceBox {
    fn default() -> Self {
        Self {
            length_fraction: 0.01,
            core_radius_fraction: 0.02,
            outer_ring_deg: 0.5,
            f_number_fraction: 0.02,
            joint_draws: 16,
            seed: 1,
            robust_draws: 0,
            min_gain: 1.5,
        }
    }
}

/// One built lantern's errors, as signed fractions in `[-1, 1]` of the box's half-widths.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ToleranceCase {
    /// `nominal`, `length +`, `core radius -`, ..., `joint 3`.
    pub name: String,
    pub length: f64,
    pub core_radius: f64,
    pub outer_ring: f64,
    pub f_number: f64,
}

impl ToleranceCase {
    fn new(name: impl Into<String>, [length, core_radius, outer_ring, f_number]: [f64; 4]) -> Self {
        Self {
            name: name.into(),
            length,
            core_radius,
            outer_ring,
            f_number,
        }
    }

    /// `design` built with these errors in `tolerances`: length and core radius scaled, the
    /// outermost ring rotated, the f-number scaled.
    pub fn apply(&self, design: &LanternDesign, tolerances: &ToleranceBox) -> LanternDesign {
        let mut built = design.clone();
        built.length_um *= 1.0 + self.length * tolerances.length_fraction;
        built.core_radius_um *= 1.0 + self.core_radius * tolerances.core_radius_fraction;
        if let Some(k) = outer_ring(&built) {
            built.rings[k].angle_deg += self.outer_ring * tolerances.outer_ring_deg;
        }
        built.f_number *= 1.0 + self.f_number * tolerances.f_number_fraction;
        built
    }
}

/// The index of `design`'s outermost ring (the largest radius; the last listed of equals).
pub fn outer_ring(design: &LanternDesign) -> Option<usize> {
    (0..design.rings.len()).max_by(|&a, &b| design.rings[a].radius_um.total_cmp(&design.rings[b].radius_um))
}

impl ToleranceBox {
    /// Checks the half-widths (finite, non-negative, under 50 %) and the gain threshold.
    pub fn validated(self) -> Result<Self> {
        let check = |name: &str, v: f64, max: f64| {
            if v.is_finite() && (0.0..max).contains(&v) {
                Ok(())
            } else {
                Err(DesignError::Parameter {
                    name: format!("[tolerance] {name}"),
                    value: v,
                    expected: format!("finite, in [0, {max})"),
                })
            }
        };
        check("length_fraction", self.length_fraction, 0.5)?;
        check("core_radius_fraction", self.core_radius_fraction, 0.5)?;
        check("outer_ring_deg", self.outer_ring_deg, 180.0)?;
        check("f_number_fraction", self.f_number_fraction, 0.5)?;
        check("min_gain", self.min_gain, f64::INFINITY)?;
        if self.robust_draws > self.joint_draws {
            return Err(DesignError::Parameter {
                name: "[tolerance] robust_draws".into(),
                value: self.robust_draws as f64,
                expected: format!("at most joint_draws = {}", self.joint_draws),
            });
        }
        Ok(self)
    }

    /// The nominal design, each error alone at `+` and `-` its half-width, then the joint draws
    /// (uniform in the box, from `seed`; the same for any thread count or candidate).
    pub fn cases(&self) -> Vec<ToleranceCase> {
        let mut cases = vec![ToleranceCase::new("nominal", [0.0; 4])];
        let names = ["length", "core radius", "outer ring", "f-number"];
        for (k, name) in names.iter().enumerate() {
            for (sign, label) in [(1.0, '+'), (-1.0, '-')] {
                let mut errors = [0.0; 4];
                errors[k] = sign;
                cases.push(ToleranceCase::new(format!("{name} {label}"), errors));
            }
        }
        cases.extend(self.joint_cases(self.joint_draws));
        cases
    }

    /// The first `n` joint draws.
    pub fn joint_cases(&self, n: usize) -> Vec<ToleranceCase> {
        let mut rng = StdRng::seed_from_u64(self.seed);
        (0..n)
            .map(|i| {
                let errors = std::array::from_fn(|_| rng.random_range(-1.0..=1.0));
                ToleranceCase::new(format!("joint {i}"), errors)
            })
            .collect()
    }

    /// The cases a robust search averages over: the nominal design and the first `robust_draws`
    /// joint draws (just the nominal one when `robust_draws` is 0).
    pub fn robust_cases(&self) -> Vec<ToleranceCase> {
        let mut cases = vec![ToleranceCase::new("nominal", [0.0; 4])];
        cases.extend(self.joint_cases(self.robust_draws));
        cases
    }
}

/// The gains of a tolerance study: the reference's CRB over each case's (infeasible cases
/// excluded, and counted).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct GainSummary {
    pub nominal: f64,
    pub min: f64,
    pub median: f64,
    pub max: f64,
    /// Cases whose design could not be built or scored.
    pub failed: usize,
    /// Whether the gain fell below the box's `min_gain` anywhere (a failed case counts).
    pub fragile: bool,
}

/// Summarises `gains` (one per case, the nominal first; `None` where the case failed).
pub fn summarise_gains(gains: &[Option<f64>], min_gain: f64) -> GainSummary {
    let mut ok: Vec<f64> = gains.iter().flatten().copied().collect();
    ok.sort_by(f64::total_cmp);
    let failed = gains.len() - ok.len();
    let median = match ok.len() {
        0 => f64::NAN,
        n if n % 2 == 1 => ok[n / 2],
        n => 0.5 * (ok[n / 2 - 1] + ok[n / 2]),
    };
    let min = ok.first().copied().unwrap_or(f64::NAN);
    GainSummary {
        nominal: gains.first().copied().flatten().unwrap_or(f64::NAN),
        min,
        median,
        max: ok.last().copied().unwrap_or(f64::NAN),
        failed,
        fragile: failed > 0 || ok.is_empty() || min < min_gain,
    }
}

/// One case of a tolerance study: the lantern as built and its figures.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CaseResult {
    pub case: ToleranceCase,
    pub length_um: f64,
    pub core_radius_um: f64,
    pub outer_ring_angle_deg: f64,
    pub f_number: f64,
    /// The figures (none where the built lantern could not be scored).
    pub figures: Option<FiguresOfMerit>,
    /// `ok`, or why it could not be scored.
    pub status: String,
    /// The reference's CRB over this case's.
    pub gain: Option<f64>,
}

/// A design's tolerance study against a reference design (the paper's lantern) scored nominally
/// on the same level.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ToleranceReport {
    pub tolerances: ToleranceBox,
    pub fidelity: String,
    pub reference: FiguresOfMerit,
    pub cases: Vec<CaseResult>,
    pub gain: GainSummary,
    /// The lowest throughput over the cases that could be scored.
    pub min_throughput: f64,
}

/// Scores `design` in every case of `study`'s tolerance box at `fidelity` against `reference`
/// (the reference design's nominal figures there), calling `on_case` as each case finishes (each
/// fibre error is a beam propagation of its own; the f-number's cases read the nominal ports from
/// `cache_dir` when given).
pub fn tolerance_study(
    study: &DesignStudy,
    design: &LanternDesign,
    reference: FiguresOfMerit,
    fidelity: &Fidelity,
    cache_dir: Option<&Path>,
    on_step: &(dyn Fn() + Sync),
    on_case: &mut dyn FnMut(&CaseResult),
) -> ToleranceReport {
    let tolerances = study.tolerances;
    let cases: Vec<CaseResult> = tolerances
        .cases()
        .into_iter()
        .map(|case| {
            let built = case.apply(design, &tolerances);
            let (figures, status) = match study.figures(&built, fidelity, cache_dir, on_step) {
                Ok(f) => (Some(f), "ok".to_string()),
                Err(e) => (None, e.to_string()),
            };
            let gain = figures.map(|f| reference.crb_rad / f.crb_rad);
            let result = CaseResult {
                length_um: built.length_um,
                core_radius_um: built.core_radius_um,
                outer_ring_angle_deg: outer_ring(&built).map_or(f64::NAN, |k| built.rings[k].angle_deg),
                f_number: built.f_number,
                case,
                figures,
                status,
                gain,
            };
            on_case(&result);
            result
        })
        .collect();
    let gains: Vec<Option<f64>> = cases.iter().map(|c| c.gain).collect();
    let min_throughput = cases
        .iter()
        .filter_map(|c| c.figures.map(|f| f.throughput))
        .fold(f64::INFINITY, f64::min);
    ToleranceReport {
        tolerances,
        fidelity: fidelity.describe(),
        reference,
        gain: summarise_gains(&gains, tolerances.min_gain),
        min_throughput,
        cases,
    }
}
