//! The free parameters of a search and their bounds. The optimisers work in normalised
//! coordinates `u` in `[0, 1]^k`; parameter `i` is `min_i + u_i (max_i - min_i)`.

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};

use crate::error::{DesignError, Result};
use crate::lantern_design::LanternDesign;

/// A continuous design parameter.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Parameter {
    CladdingRadiusUm,
    CoreRadiusUm,
    /// Radius of ring `k` (0 is the first ring listed).
    RingRadiusUm(usize),
    /// Rotation of ring `k`, degrees: rotating one ring against another breaks the lantern's
    /// mirror symmetry.
    RingAngleDeg(usize),
    IndexContrast,
    JacketNa,
    TaperFactor,
    LengthUm,
    FNumber,
}

impl fmt::Display for Parameter {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::CladdingRadiusUm => write!(f, "cladding_radius_um"),
            Self::CoreRadiusUm => write!(f, "core_radius_um"),
            Self::RingRadiusUm(k) => write!(f, "ring_radius_um[{k}]"),
            Self::RingAngleDeg(k) => write!(f, "ring_angle_deg[{k}]"),
            Self::IndexContrast => write!(f, "index_contrast"),
            Self::JacketNa => write!(f, "jacket_na"),
            Self::TaperFactor => write!(f, "taper_factor"),
            Self::LengthUm => write!(f, "length_um"),
            Self::FNumber => write!(f, "f_number"),
        }
    }
}

impl FromStr for Parameter {
    type Err = String;

    fn from_str(s: &str) -> std::result::Result<Self, String> {
        Ok(match s {
            "cladding_radius_um" => Self::CladdingRadiusUm,
            "core_radius_um" => Self::CoreRadiusUm,
            "index_contrast" => Self::IndexContrast,
            "jacket_na" => Self::JacketNa,
            "taper_factor" => Self::TaperFactor,
            "length_um" => Self::LengthUm,
            "f_number" => Self::FNumber,
            _ => {
                let ring = |prefix: &str| -> Option<std::result::Result<usize, String>> {
                    let k = s.strip_prefix(prefix)?.strip_suffix(']')?;
                    Some(
                        k.parse()
                            .map_err(|_| format!("`{s}`: the ring index must be a whole number")),
                    )
                };
                if let Some(k) = ring("ring_radius_um[") {
                    Self::RingRadiusUm(k?)
                } else if let Some(k) = ring("ring_angle_deg[") {
                    Self::RingAngleDeg(k?)
                } else {
                    return Err(format!(
                        "unknown parameter `{s}` (expected cladding_radius_um, core_radius_um, ring_radius_um[k], \
                         ring_angle_deg[k], index_contrast, jacket_na, taper_factor, length_um or f_number)"
                    ));
                }
            }
        })
    }
}

impl Serialize for Parameter {
    fn serialize<S: serde::Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        s.serialize_str(&self.to_string())
    }
}

impl<'de> Deserialize<'de> for Parameter {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> std::result::Result<Self, D::Error> {
        String::deserialize(d)?.parse().map_err(serde::de::Error::custom)
    }
}

impl Parameter {
    /// Its value in `design`.
    pub fn get(&self, design: &LanternDesign) -> f64 {
        match *self {
            Self::CladdingRadiusUm => design.cladding_radius_um,
            Self::CoreRadiusUm => design.core_radius_um,
            Self::RingRadiusUm(k) => design.rings.get(k).map_or(f64::NAN, |r| r.radius_um),
            Self::RingAngleDeg(k) => design.rings.get(k).map_or(f64::NAN, |r| r.angle_deg),
            Self::IndexContrast => design.index_contrast,
            Self::JacketNa => design.jacket_na,
            Self::TaperFactor => design.taper_factor,
            Self::LengthUm => design.length_um,
            Self::FNumber => design.f_number,
        }
    }

    /// Sets it in `design`.
    pub fn set(&self, design: &mut LanternDesign, value: f64) {
        match *self {
            Self::CladdingRadiusUm => design.cladding_radius_um = value,
            Self::CoreRadiusUm => design.core_radius_um = value,
            Self::RingRadiusUm(k) => {
                if let Some(ring) = design.rings.get_mut(k) {
                    ring.radius_um = value;
                }
            }
            Self::RingAngleDeg(k) => {
                if let Some(ring) = design.rings.get_mut(k) {
                    ring.angle_deg = value;
                }
            }
            Self::IndexContrast => design.index_contrast = value,
            Self::JacketNa => design.jacket_na = value,
            Self::TaperFactor => design.taper_factor = value,
            Self::LengthUm => design.length_um = value,
            Self::FNumber => design.f_number = value,
        }
    }
}

/// One free parameter and its bounds.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FreeParameter {
    pub parameter: Parameter,
    pub min: f64,
    pub max: f64,
}

/// The free parameters over a base design.
#[derive(Debug, Clone, PartialEq)]
pub struct DesignSpace {
    pub base: LanternDesign,
    pub free: Vec<FreeParameter>,
}

impl DesignSpace {
    /// Checks bounds (finite, `min < max`), ring indices and repeats, and that the base design
    /// lies inside the bounds.
    pub fn new(base: LanternDesign, free: Vec<FreeParameter>, origin: &str) -> Result<Self> {
        for (i, f) in free.iter().enumerate() {
            let name = f.parameter.to_string();
            if !(f.min.is_finite() && f.max.is_finite() && f.min < f.max) {
                return Err(DesignError::config(
                    origin,
                    format!("{name}: bounds [{}, {}] must be finite with min < max", f.min, f.max),
                ));
            }
            if let Parameter::RingRadiusUm(k) | Parameter::RingAngleDeg(k) = f.parameter
                && k >= base.rings.len()
            {
                return Err(DesignError::config(
                    origin,
                    format!("{name}: the design has rings 0..{}", base.rings.len().saturating_sub(1)),
                ));
            }
            if free[..i].iter().any(|g| g.parameter == f.parameter) {
                return Err(DesignError::config(origin, format!("{name} is free twice")));
            }
            let v = f.parameter.get(&base);
            if !(f.min..=f.max).contains(&v) {
                return Err(DesignError::config(
                    origin,
                    format!(
                        "{name}: the base design's {v} lies outside the bounds [{}, {}]",
                        f.min, f.max
                    ),
                ));
            }
        }
        Ok(Self { base, free })
    }

    /// Number of free parameters.
    pub fn dimension(&self) -> usize {
        self.free.len()
    }

    /// The design at normalised coordinates `u` (clamped into the box).
    pub fn design(&self, u: &[f64]) -> LanternDesign {
        let mut design = self.base.clone();
        for (f, &ui) in self.free.iter().zip(u) {
            f.parameter
                .set(&mut design, f.min + ui.clamp(0.0, 1.0) * (f.max - f.min));
        }
        design
    }

    /// Physical values of the free parameters at `u`.
    pub fn values(&self, u: &[f64]) -> Vec<f64> {
        let design = self.design(u);
        self.free.iter().map(|f| f.parameter.get(&design)).collect()
    }

    /// Normalised coordinates of the base design.
    pub fn base_coordinates(&self) -> Vec<f64> {
        self.free
            .iter()
            .map(|f| (f.parameter.get(&self.base) - f.min) / (f.max - f.min))
            .collect()
    }
}
