//! A lantern's input basis by beam propagation (Lin et al. 2022): the LP01 mode of each
//! single-mode core is launched at the large end, with unit power, and propagated through the
//! taper to the multimode entrance.
//!
//! The run goes from the single-mode end to the entrance through the reversed structure, so it
//! computes `V e_p = U^T e_p` where `U` is the forward (entrance to ports) propagator: for the
//! symmetric operator of the scalar wave equation, reversing the order of the steps transposes the
//! product. The port amplitude of an entrance field `E` is then `(U E)_p = sum (U^T e_p) E`, so
//! the basis field is `b_p = conj(V e_p)` and `a_p = <b_p, E>` with the conjugating overlap of
//! [`crate::input_basis::InputBasis`], losses included.
//!
//! The grid, its absorbing layers and the scheme are symmetric under the mirrors `x -> -x`,
//! `y -> -y` and both; when a mirror maps the lantern onto itself, a port that it maps onto
//! another port's core has that port's field mirrored (equal up to rounding), so it is not
//! propagated again: the paper's lantern (hexagonal rings with a vertex on the x axis) needs 7
//! propagations for its 19 ports.

use std::path::{Path, PathBuf};

use num_complex::Complex64 as C64;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::array_io::{Array, NpzOut, NpzReader};
use crate::bpm::{BpmSettings, Field, Propagator};
use crate::error::{ModelError, Result};
use crate::fibre_modes::StepIndexFibre;
use crate::grid::Grid;
use crate::input_basis::InputBasis;
use crate::lantern_geometry::LanternGeometry;

/// Everything that determines a basis run (and its cache key).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BasisRun {
    pub geometry: LanternGeometry,
    pub settings: BpmSettings,
    /// Reference index `n0`; the cladding index when not given.
    pub reference_index: Option<f64>,
    /// Side of the square window around the axis kept in the basis file.
    pub window_um: f64,
}

/// One port's result.
#[derive(Debug, Clone)]
pub struct PortField {
    pub port: usize,
    /// `b_p` on the window, row-major.
    pub field: Vec<C64>,
    /// Power on the whole grid after each step, from the launch (1) to the entrance.
    pub power_along_z: Vec<f64>,
}

/// A mirror of the transverse plane about an axis of the (centred, square) grid.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mirror {
    /// `x -> -x`.
    X,
    /// `y -> -y`.
    Y,
    /// Both: the half turn.
    Xy,
}

impl Mirror {
    const ALL: [Mirror; 3] = [Mirror::X, Mirror::Y, Mirror::Xy];

    fn point(self, x: f64, y: f64) -> (f64, f64) {
        match self {
            Mirror::X => (-x, y),
            Mirror::Y => (x, -y),
            Mirror::Xy => (-x, -y),
        }
    }

    /// A row-major `n x n` field on a grid centred on the axis, mirrored.
    fn field(self, field: &[C64], n: usize) -> Vec<C64> {
        let (flip_x, flip_y) = (self != Mirror::Y, self != Mirror::X);
        (0..n * n)
            .map(|i| {
                let (iy, ix) = (i / n, i % n);
                let sy = if flip_y { n - 1 - iy } else { iy };
                let sx = if flip_x { n - 1 - ix } else { ix };
                field[sy * n + sx]
            })
            .collect()
    }
}

/// The core that `mirror` maps core `port` onto, if the mirror maps every core onto a core of the
/// same radius (the cladding is centred, so it is then a symmetry of the whole lantern).
fn mirrored_core(geometry: &LanternGeometry, mirror: Mirror, port: usize) -> Option<usize> {
    let image = |c: &crate::lantern_geometry::Core| {
        let (x, y) = mirror.point(c.x_um, c.y_um);
        let tolerance = 1e-9 * (1.0 + x.abs() + y.abs());
        geometry.cores.iter().position(|d| {
            (d.x_um - x).abs() < tolerance && (d.y_um - y).abs() < tolerance && (d.radius_um - c.radius_um).abs() < 1e-9
        })
    };
    if geometry.cores.iter().all(|c| image(c).is_some()) {
        image(&geometry.cores[port])
    } else {
        None
    }
}

/// Bumped whenever the propagator's numbers change, so stale cache entries are not reused.
const SCHEME_VERSION: &str = "fd-bpm-pr-adi-1";

impl BasisRun {
    /// Reference index in use.
    pub fn n0(&self) -> f64 {
        self.reference_index.unwrap_or(self.geometry.cladding_index)
    }

    /// Number of steps and the step that divides the length exactly.
    pub fn steps(&self) -> (usize, f64) {
        let steps = (self.geometry.length_um / self.settings.dz_um).round().max(1.0) as usize;
        (steps, self.geometry.length_um / steps as f64)
    }

    /// The kept window, a sub-grid of the BPM grid centred on the axis.
    pub fn window(&self) -> Result<(Grid, usize)> {
        let grid = self.settings.grid()?;
        let n = ((self.window_um / self.settings.dx_um).round() as usize).clamp(2, grid.nx);
        let n = n - (grid.nx - n) % 2; // centred exactly: equal margins
        let offset = (grid.nx - n) / 2;
        Ok((
            Grid {
                nx: n,
                ny: n,
                delta: grid.delta,
                x0: grid.x(offset),
                y0: grid.y(offset),
            },
            offset,
        ))
    }

    /// A stable 64-bit key (FNV-1a) of everything that determines the result.
    pub fn cache_key(&self) -> String {
        let text = format!(
            "{SCHEME_VERSION}\n{}\n{:?}\n{}\n{}",
            self.geometry.to_toml(),
            self.settings,
            self.n0(),
            self.window_um
        );
        let mut h: u64 = 0xcbf2_9ce4_8422_2325;
        for b in text.bytes() {
            h ^= u64::from(b);
            h = h.wrapping_mul(0x0000_0100_0000_01b3);
        }
        format!("{h:016x}")
    }

    /// Checks that the grid holds the large end with room to spare.
    pub fn validated(self) -> Result<Self> {
        let grid = self.settings.grid()?;
        let big = self.geometry.cladding_radius_um * self.geometry.taper_factor.max(1.0);
        let inner = 0.5 * grid.nx as f64 * grid.delta - self.settings.pml_cells as f64 * grid.delta;
        if big >= inner {
            return Err(ModelError::Physics(format!(
                "the cladding reaches {big:.1} um from the axis at its large end, beyond the {inner:.1} um inside the absorbing layers: widen the grid"
            )));
        }
        if !(self.window_um.is_finite() && self.window_um > 0.0) {
            return Err(ModelError::Parameter {
                name: "window_um",
                value: self.window_um,
                expected: "> 0".into(),
            });
        }
        Ok(self)
    }

    /// The LP01 field of port `p`'s core at the single-mode end, with unit power on the grid.
    pub fn launch(&self, grid: &Grid, port: usize) -> Field {
        let g = &self.geometry;
        let s = g.scale_at(g.length_um);
        let core = g.cores[port];
        let fibre = StepIndexFibre {
            core_radius_um: core.radius_um * s,
            core_index: g.core_index,
            cladding_index: g.cladding_index,
            wavelength_um: g.wavelength_um,
        };
        let mode = fibre.guided_modes().expect("validated indices guide LP01")[0];
        let samples = fibre.sample(&mode, grid, core.x_um * s, core.y_um * s);
        let norm = (samples.iter().map(|v| v * v).sum::<f64>() * grid.weight()).sqrt();
        let values: Vec<C64> = samples.iter().map(|v| C64::new(v / norm, 0.0)).collect();
        Field::from_complex(grid.nx, &values)
    }

    /// Back-propagates one port; `on_step` is called after every step.
    pub fn propagate_port(&self, port: usize, on_step: &(dyn Fn() + Sync)) -> Result<PortField> {
        let (steps, dz) = self.steps();
        let settings = BpmSettings {
            dz_um: dz,
            ..self.settings
        };
        let mut prop = Propagator::new(&settings, self.geometry.wavelength_um, self.n0())?;
        let grid = prop.grid().clone();
        let mut field = self.launch(&grid, port);
        let mut n2 = vec![0.0; grid.len()];
        let mut power_along_z = Vec::with_capacity(steps + 1);
        power_along_z.push(field.norm_sqr() * grid.weight());
        for j in 0..steps {
            let z_mid = self.geometry.length_um - (j as f64 + 0.5) * dz;
            self.geometry.index_squared(&grid, z_mid, &mut n2);
            prop.step(&mut field, &n2);
            power_along_z.push(field.norm_sqr() * grid.weight());
            on_step();
        }
        let (window, offset) = self.window()?;
        let mut out = Vec::with_capacity(window.len());
        for iy in 0..window.ny {
            for ix in 0..window.nx {
                let p = (iy + offset) * grid.nx + ix + offset;
                out.push(C64::new(field.re[p], -field.im[p]));
            }
        }
        Ok(PortField {
            port,
            field: out,
            power_along_z,
        })
    }

    /// For each port, the lower-numbered port and the symmetry of the lantern that maps that
    /// port's core onto its own (`None`: no such port, it is propagated).
    pub fn mirror_sources(&self) -> Vec<Option<(usize, Mirror)>> {
        (0..self.geometry.ports())
            .map(|p| {
                Mirror::ALL
                    .iter()
                    .filter_map(|&m| mirrored_core(&self.geometry, m, p).map(|q| (q, m)))
                    .filter(|&(q, _)| q < p)
                    .min_by_key(|&(q, _)| q)
            })
            .collect()
    }

    /// Every port: those that no symmetry relates to a lower-numbered one in parallel (from
    /// `cache_dir` when present there), the others mirrored from them.
    pub fn propagate_all(&self, cache_dir: Option<&Path>, on_step: &(dyn Fn() + Sync)) -> Result<Vec<PortField>> {
        let sources = self.mirror_sources();
        let propagated: Vec<Option<PortField>> = sources
            .par_iter()
            .enumerate()
            .map(|(p, source)| match source {
                None => self.port_cached(p, cache_dir, on_step).map(Some),
                Some(_) => Ok(None),
            })
            .collect::<Result<_>>()?;
        let n = self.window()?.0.nx;
        Ok(sources
            .iter()
            .enumerate()
            .map(|(p, source)| match source {
                None => propagated[p].clone().expect("propagated above"),
                Some((q, mirror)) => {
                    let original = propagated[*q].as_ref().expect("a source is propagated");
                    self.skip_steps(on_step);
                    PortField {
                        port: p,
                        field: mirror.field(&original.field, n),
                        power_along_z: original.power_along_z.clone(),
                    }
                }
            })
            .collect())
    }

    /// Reports a port's steps done without propagating it (read from the cache or mirrored), so a
    /// progress count stays whole.
    fn skip_steps(&self, on_step: &(dyn Fn() + Sync)) {
        for _ in 0..self.steps().0 {
            on_step();
        }
    }

    /// One port, from the cache when present, else computed and stored there.
    pub fn port_cached(&self, port: usize, cache_dir: Option<&Path>, on_step: &(dyn Fn() + Sync)) -> Result<PortField> {
        let Some(dir) = cache_dir else {
            return self.propagate_port(port, on_step);
        };
        let path = dir.join(format!("bpm-{}-port{port}.npz", self.cache_key()));
        if let Ok(cached) = read_port(&path, port) {
            self.skip_steps(on_step);
            return Ok(cached);
        }
        let result = self.propagate_port(port, on_step)?;
        std::fs::create_dir_all(dir).map_err(|source| ModelError::Io {
            path: dir.to_path_buf(),
            source,
        })?;
        let (window, _) = self.window()?;
        let tmp = path.with_extension("partial");
        let mut out = NpzOut::create(&tmp)?;
        out.add("field", &[window.ny, window.nx], &result.field)?;
        out.add("power_along_z", &[result.power_along_z.len()], &result.power_along_z)?;
        out.finish()?;
        std::fs::rename(&tmp, &path).map_err(|source| ModelError::Io {
            path: path.clone(),
            source,
        })?;
        Ok(result)
    }
}

fn read_port(path: &Path, port: usize) -> Result<PortField> {
    let mut npz = NpzReader::open(path)?;
    let field: Array<C64> = npz.required("field", "complex128 [ny, nx]")?;
    let power: Array<f64> = npz.required("power_along_z", "float64 [steps + 1]")?;
    Ok(PortField {
        port,
        field: field.data,
        power_along_z: power.data,
    })
}

/// Writes a basis file: `fields` complex128 `[N, ny, nx]`, `x_um`, `y_um` float64 (pixel
/// centres), and `power_along_z` float64 `[N, steps + 1]` with `z_um` float64 `[steps + 1]`
/// (distance from the single-mode end).
pub fn save_basis(path: &Path, window: &Grid, ports: &[PortField], dz_um: f64) -> Result<()> {
    let mut out = NpzOut::create(path)?;
    let fields: Vec<C64> = ports.iter().flat_map(|p| p.field.iter().copied()).collect();
    out.add("fields", &[ports.len(), window.ny, window.nx], &fields)?;
    out.add("x_um", &[window.nx], &window.xs())?;
    out.add("y_um", &[window.ny], &window.ys())?;
    let steps = ports.first().map_or(0, |p| p.power_along_z.len());
    let power: Vec<f64> = ports.iter().flat_map(|p| p.power_along_z.iter().copied()).collect();
    out.add("power_along_z", &[ports.len(), steps], &power)?;
    let z: Vec<f64> = (0..steps).map(|j| j as f64 * dz_um).collect();
    out.add("z_um", &[steps], &z)?;
    out.finish()
}

/// Reads a basis file (`fields`, `x_um`, `y_um`) as an input basis, checking that the pixel
/// centres form a regular square grid.
pub fn load_basis(path: &Path) -> Result<InputBasis> {
    let origin = path.display().to_string();
    let mut npz = NpzReader::open(path)?;
    let fields: Array<C64> = npz.required("fields", "complex128 [N, ny, nx]")?;
    fields.require_shape(&origin, "fields", &[None, None, None])?;
    let (n, ny, nx) = (fields.shape[0], fields.shape[1], fields.shape[2]);
    let xs: Array<f64> = npz.required("x_um", "float64 [nx]")?;
    xs.require_shape(&origin, "x_um", &[Some(nx)])?;
    let ys: Array<f64> = npz.required("y_um", "float64 [ny]")?;
    ys.require_shape(&origin, "y_um", &[Some(ny)])?;
    fields.require_finite(&origin, "fields")?;
    xs.require_finite(&origin, "x_um")?;
    ys.require_finite(&origin, "y_um")?;
    let regular = |c: &[f64]| -> Option<f64> {
        let d = (c.last()? - c.first()?) / (c.len() as f64 - 1.0);
        (d > 0.0 && c.windows(2).all(|w| ((w[1] - w[0]) - d).abs() < 1e-9 * d.max(1.0))).then_some(d)
    };
    let (dx, dy) = (regular(&xs.data), regular(&ys.data));
    let delta = match (dx, dy) {
        (Some(dx), Some(dy)) if (dx - dy).abs() < 1e-9 * dx => dx,
        _ => {
            return Err(ModelError::Physics(format!(
                "{origin}: x_um and y_um must be evenly spaced pixel centres with the same pitch"
            )));
        }
    };
    let grid = Grid {
        nx,
        ny,
        delta,
        x0: xs.data[0],
        y0: ys.data[0],
    };
    let labels = (0..n).map(|p| format!("port {p}")).collect();
    InputBasis::new(grid, fields.data, labels)
}

/// Default cache folder: `$LANTERN_CACHE_DIR`, else `$HOME/.cache/lantern`.
pub fn default_cache_dir() -> Option<PathBuf> {
    std::env::var_os("LANTERN_CACHE_DIR")
        .map(PathBuf::from)
        .or_else(|| std::env::var_os("HOME").map(|h| PathBuf::from(h).join(".cache/lantern")))
}
