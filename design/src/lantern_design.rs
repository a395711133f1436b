//! A lantern design: the physical parameters a designer chooses (entrance cladding and core radii,
//! rings of cores, index contrast, jacket NA, taper, injection f-number, sensed modes), from
//! which the geometry of [`LanternGeometry`] and the [`Injection`] follow. Lengths at the
//! multimode entrance, in micrometres; the default is the paper's lantern (design.md).

use lantern_model::Injection;
use lantern_model::lantern_geometry::{Core, LanternGeometry, TaperProfile};
use serde::{Deserialize, Serialize};

use crate::error::{DesignError, Result};

/// How the cores of one ring are placed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum RingShape {
    /// Evenly spaced on a circle of the ring's radius.
    #[default]
    Circle,
    /// Evenly spaced along the perimeter of a regular hexagon whose corners are at the ring's
    /// radius (count a multiple of 6): the hexagonal lattice's rings, corners first on each side.
    Hexagon,
}

/// One ring of `count` cores (`count = 1` with radius 0 is the centre core).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Ring {
    pub count: usize,
    pub radius_um: f64,
    #[serde(default)]
    pub shape: RingShape,
    /// Angle of the first core from +x, degrees.
    #[serde(default)]
    pub angle_deg: f64,
}

impl Ring {
    /// Core centres `(x, y)` in micrometres.
    pub fn positions(&self) -> Result<Vec<(f64, f64)>> {
        let rotate = |(x, y): (f64, f64)| {
            let (s, c) = self.angle_deg.to_radians().sin_cos();
            (c * x - s * y, s * x + c * y)
        };
        match self.shape {
            RingShape::Circle => Ok((0..self.count)
                .map(|k| {
                    let t = std::f64::consts::TAU * k as f64 / self.count as f64;
                    rotate((self.radius_um * t.cos(), self.radius_um * t.sin()))
                })
                .collect()),
            RingShape::Hexagon => {
                if self.count == 0 || self.count % 6 != 0 {
                    return Err(DesignError::Parameter {
                        name: "ring count".into(),
                        value: self.count as f64,
                        expected: "a multiple of 6 for a hexagonal ring".into(),
                    });
                }
                let per_side = self.count / 6;
                let corner = |s: usize| {
                    let t = std::f64::consts::FRAC_PI_3 * s as f64;
                    (self.radius_um * t.cos(), self.radius_um * t.sin())
                };
                Ok((0..self.count)
                    .map(|k| {
                        let (side, j) = (k / per_side, k % per_side);
                        let (a, b) = (corner(side), corner(side + 1));
                        let t = j as f64 / per_side as f64;
                        rotate((a.0 + t * (b.0 - a.0), a.1 + t * (b.1 - a.1)))
                    })
                    .collect())
            }
        }
    }
}

/// A lantern design.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LanternDesign {
    pub wavelength_um: f64,
    /// Radius of the multimode region at the entrance.
    pub cladding_radius_um: f64,
    /// Radius of every single-mode core at the entrance (x taper_factor at the single-mode end).
    pub core_radius_um: f64,
    pub cladding_index: f64,
    /// Core index minus cladding index.
    pub index_contrast: f64,
    /// Numerical aperture of the cladding against the jacket, `sqrt(n_cl^2 - n_jacket^2)`.
    pub jacket_na: f64,
    pub taper_factor: f64,
    pub length_um: f64,
    pub taper: TaperProfile,
    /// F-number of the beam injected into the lantern.
    pub f_number: f64,
    /// Rings of cores, one port per core.
    pub rings: Vec<Ring>,
    /// Noll indices of the sensed Zernike modes.
    pub sensed_nolls: Vec<usize>,
}

impl Default for LanternDesign {
    /// The paper's 19-port lantern at f/6.5 sensing Noll 2..10 (design.md).
    fn default() -> Self {
        Self {
            wavelength_um: 1.55,
            cladding_radius_um: 18.5,
            core_radius_um: 0.275,
            cladding_index: 1.4504,
            index_contrast: 1.46076 - 1.4504,
            jacket_na: 0.125,
            taper_factor: 8.0,
            length_um: 60_000.0,
            taper: TaperProfile::Linear,
            f_number: 6.5,
            rings: vec![
                Ring {
                    count: 1,
                    radius_um: 0.0,
                    shape: RingShape::Circle,
                    angle_deg: 0.0,
                },
                Ring {
                    count: 6,
                    radius_um: 7.4,
                    shape: RingShape::Hexagon,
                    angle_deg: 0.0,
                },
                Ring {
                    count: 12,
                    radius_um: 14.8,
                    shape: RingShape::Hexagon,
                    angle_deg: 0.0,
                },
            ],
            sensed_nolls: (2..=10).collect(),
        }
    }
}

impl LanternDesign {
    /// The paper's design with the ring layout of a 3-, 6- or 19-port lantern, the entrance
    /// radius set for an entrance V number that guides about as many LP modes as ports
    /// (3.2, 4.5 and the paper's 9.37) and the rings at the paper's fractions of it.
    pub fn preset(ports: usize) -> Result<Self> {
        let paper = Self::default();
        let (v, rings): (f64, Vec<(usize, f64, RingShape)>) = match ports {
            19 => return Ok(paper),
            3 => (3.2, vec![(3, 0.5, RingShape::Circle)]),
            6 => (4.5, vec![(1, 0.0, RingShape::Circle), (5, 0.55, RingShape::Circle)]),
            _ => {
                return Err(DesignError::Parameter {
                    name: "ports".into(),
                    value: ports as f64,
                    expected: "3, 6 or 19 for a preset layout".into(),
                });
            }
        };
        let radius = v * paper.wavelength_um / (std::f64::consts::TAU * paper.jacket_na);
        Ok(Self {
            cladding_radius_um: radius,
            rings: rings
                .into_iter()
                .map(|(count, fraction, shape)| Ring {
                    count,
                    radius_um: fraction * radius,
                    shape,
                    angle_deg: 0.0,
                })
                .collect(),
            ..paper
        })
    }

    /// A design from TOML (a `best_design.toml`, or a study's `[design]` table on its own), its
    /// sensed modes checked.
    pub fn from_toml(text: &str, origin: &str) -> Result<Self> {
        let design: Self = toml::from_str(text)
            .map_err(|e| DesignError::config(origin, lantern_model::toml_errors::describe_toml_error(text, &e)))?;
        design.check_modes()?;
        Ok(design)
    }

    /// Whether a TOML text is a design (it has `rings`) rather than a `lantern bpm` geometry.
    pub fn is_design_toml(text: &str) -> bool {
        text.parse::<toml::Table>().is_ok_and(|t| t.contains_key("rings"))
    }

    /// The design as TOML (the `[design]` table of a study's config).
    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("a design serialises")
    }

    /// Number of ports.
    pub fn ports(&self) -> usize {
        self.rings.iter().map(|r| r.count).sum()
    }

    /// Jacket index from the cladding index and the jacket NA.
    pub fn jacket_index(&self) -> f64 {
        (self.cladding_index * self.cladding_index - self.jacket_na * self.jacket_na).sqrt()
    }

    /// V number of the entrance (the cladding as core, the jacket as cladding).
    pub fn entrance_v_number(&self) -> f64 {
        std::f64::consts::TAU * self.cladding_radius_um * self.jacket_na / self.wavelength_um
    }

    /// The geometry `lantern bpm` takes, validated.
    pub fn geometry(&self) -> Result<LanternGeometry> {
        if !(self.jacket_na > 0.0 && self.jacket_na < self.cladding_index) {
            return Err(DesignError::Parameter {
                name: "jacket_na".into(),
                value: self.jacket_na,
                expected: format!("in (0, cladding_index = {})", self.cladding_index),
            });
        }
        let mut cores = Vec::with_capacity(self.ports());
        for ring in &self.rings {
            for (x_um, y_um) in ring.positions()? {
                cores.push(Core {
                    x_um,
                    y_um,
                    radius_um: self.core_radius_um,
                });
            }
        }
        let geometry = LanternGeometry {
            wavelength_um: self.wavelength_um,
            jacket_index: self.jacket_index(),
            cladding_index: self.cladding_index,
            core_index: self.cladding_index + self.index_contrast,
            cladding_radius_um: self.cladding_radius_um,
            length_um: self.length_um,
            taper_factor: self.taper_factor,
            taper: self.taper,
            cores,
        };
        Ok(geometry.validated("design")?)
    }

    /// The injection optics: the paper's telescope (D = 10 m) at this f-number and wavelength.
    pub fn injection(&self, pupil_pixels: usize) -> Result<Injection> {
        Ok(Injection {
            pupil_pixels,
            f_number: self.f_number,
            wavelength_m: self.wavelength_um * 1e-6,
            ..Injection::default()
        }
        .validated()?)
    }

    /// Checks the sensed modes: at least one, Noll indices from 2 (piston is not sensed), no repeats.
    pub fn check_modes(&self) -> Result<()> {
        let bad = |value: f64, expected: &str| {
            Err(DesignError::Parameter {
                name: "sensed_nolls".into(),
                value,
                expected: expected.into(),
            })
        };
        if self.sensed_nolls.is_empty() {
            return bad(0.0, "at least one mode");
        }
        for (i, &j) in self.sensed_nolls.iter().enumerate() {
            if j < 2 {
                return bad(j as f64, "Noll indices from 2 (piston is invisible)");
            }
            if self.sensed_nolls[..i].contains(&j) {
                return bad(j as f64, "each mode once");
            }
        }
        Ok(())
    }
}
