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
use crate::bpm::{BpmSettings, Field, Propagator, Reference, StepPoint};
use crate::bpm_extrapolation::{entrance_modes, extrapolate};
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
    /// `b_p` on the window, row-major (Richardson's extrapolation of the solves when there are two,
    /// [`crate::bpm_extrapolation`]).
    pub field: Vec<C64>,
    /// Power on the whole grid after each step of the finest solve, from the launch (1) to the
    /// entrance.
    pub power_along_z: Vec<f64>,
    /// Power on the whole grid at the entrance of each solve, coarsest first.
    pub power_at_entrance: Vec<f64>,
    /// With two solves, the largest phase change of an extrapolated entrance-mode coefficient
    /// between them (rad): beyond [`crate::bpm_extrapolation::BRANCH_IN_DOUBT_RAD`] the
    /// extrapolation may have taken the wrong branch.
    pub largest_phase_change_rad: Option<f64>,
}

/// One propagation of a port at one step.
#[derive(Debug, Clone)]
struct Solve {
    field: Vec<C64>,
    power_along_z: Vec<f64>,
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

/// The step at either end of the z mesh, a fraction of `dz_um`, and the length over which the
/// steps grow from it by `dz_um` ([`z_mesh_um`]).
const END_STEP: f64 = 0.125;
const END_RAMP_UM: f64 = 1000.0;

/// Bumped whenever the propagator's numbers change, so stale cache entries are not reused.
const SCHEME_VERSION: &str = "fd-bpm-staggered-cayley-scaled-1";

impl BasisRun {
    /// Reference index in use.
    pub fn n0(&self) -> f64 {
        self.reference_index.unwrap_or(self.geometry.cladding_index)
    }

    /// How many times finer the grid's pitch is at the entrance than at the single-mode end: the
    /// transverse grid follows the taper (its pixels cover the same fraction of the lantern all
    /// along) as far as the grid still holds the kept window, 20 % to spare, at the entrance.
    pub fn grid_taper(&self) -> f64 {
        if !self.settings.grid_follows_taper {
            return 1.0;
        }
        let room = self.settings.width_um / (1.2 * self.window_um);
        self.geometry.taper_factor.min(room).max(1.0)
    }

    /// The grid's pitch at `z_um` from the entrance: `dx_um` at the single-mode end, linear in z
    /// down to `dx_um / grid_taper` at the entrance (linear, so the scaled frame has no curvature
    /// term; [`Self::scale_frame`]).
    pub fn pitch_at(&self, z_um: f64) -> f64 {
        let t = (z_um / self.geometry.length_um).clamp(0.0, 1.0);
        let entrance = self.settings.dx_um / self.grid_taper();
        entrance + (self.settings.dx_um - entrance) * t
    }

    /// The centred grid of the run at `z_um` (the same pixels, at the pitch there).
    pub fn grid_at(&self, z_um: f64) -> Grid {
        let n = self.settings.grid().expect("validated").nx;
        Grid::cell_centred(n, n as f64 * self.pitch_at(z_um))
    }

    /// Turns the field's samples at `z_um` into the propagated variable of the scaled frame
    /// (`into`), or back. With `x = sigma(z) xi`, `sigma` the pitch, and
    /// `psi = phi exp(i a |x|^2) / sigma`, `a = k0 n0 sigma' / (2 sigma)` (`sigma'` along the
    /// travel), the paraxial equation in `xi` keeps its form with the Laplacian over `sigma^2`
    /// and no drift (and, `sigma` linear in z, no other term): the taper's scaling is a lens
    /// whose phase this removes. `sum |phi|^2 = sum |psi|^2 sigma^2` is the power.
    fn scale_frame(&self, field: &mut Field, z_um: f64, towards_entrance: bool, into: bool) {
        let pitch = self.pitch_at(z_um);
        let slope = (self.settings.dx_um - self.pitch_at(0.0)) / self.geometry.length_um;
        let travel_slope = if towards_entrance { -slope } else { slope };
        let k = 2.0 * std::f64::consts::PI / self.geometry.wavelength_um * self.n0();
        let a = k * travel_slope / (2.0 * pitch);
        let grid = self.grid_at(z_um);
        let n = grid.nx;
        for iy in 0..n {
            for ix in 0..n {
                let (x, y) = (grid.x(ix), grid.y(iy));
                let phase = a * (x * x + y * y);
                let factor = if into {
                    C64::from_polar(pitch, -phase)
                } else {
                    C64::from_polar(1.0 / pitch, phase)
                };
                let p = iy * n + ix;
                let v = C64::new(field.re[p], field.im[p]) * factor;
                (field.re[p], field.im[p]) = (v.re, v.im);
            }
        }
    }

    /// Steps of each solve, coarsest first: one solve, or with Richardson extrapolation the
    /// coarse one and one at half its step.
    pub fn solve_steps(&self) -> Vec<usize> {
        let steps = self.base_steps();
        if self.settings.richardson {
            vec![steps, 2 * steps]
        } else {
            vec![steps]
        }
    }

    /// Distance from the entrance (um) of each of [`PortField::power_along_z`]'s values: the
    /// finest solve's mesh, from the single-mode end.
    pub fn power_z_um(&self) -> Vec<f64> {
        let finest = *self.solve_steps().last().expect("at least one solve");
        let mut z = self.mesh_um(finest);
        z.reverse();
        z
    }

    /// Steps of every solve of one port (for a progress count).
    pub fn steps_per_port(&self) -> usize {
        self.solve_steps().iter().sum()
    }

    /// Steps of the coarsest solve: [`mesh_steps`] over the lantern's length.
    fn base_steps(&self) -> usize {
        mesh_steps(self.geometry.length_um, self.settings.dz_um)
    }

    /// The boundaries of the z mesh of a solve of `steps` steps ([`z_mesh_um`]).
    pub fn mesh_um(&self, steps: usize) -> Vec<f64> {
        z_mesh_um(self.geometry.length_um, steps)
    }

    /// Propagates `field` over the mesh of `steps` steps, towards the entrance
    /// (`towards_entrance`) or away from it, calling `after_step` after each step with the field.
    /// The index profile is asked for at the same distances from the entrance, with the same
    /// numbers, whichever way the run goes.
    fn march(
        &self,
        prop: &mut Propagator,
        field: &mut Field,
        steps: usize,
        towards_entrance: bool,
        after_step: &mut dyn FnMut(&Field),
    ) {
        let mut mesh = self.mesh_um(steps);
        if towards_entrance {
            mesh.reverse();
        }
        let steps_um: Vec<f64> = mesh.windows(2).map(|w| (w[1] - w[0]).abs()).collect();
        let (start, end) = (mesh[0], mesh[mesh.len() - 1]);
        self.scale_frame(field, start, towards_entrance, true);
        let mut index_at = |point: StepPoint, out: &mut [f64]| {
            let z = match point {
                StepPoint::Boundary(k) => mesh[k],
                StepPoint::Midpoint(k) => 0.5 * (mesh[k] + mesh[k + 1]),
            };
            self.geometry.index_squared(&self.grid_at(z), z, out);
            Reference {
                n0: self.n0(),
                pitch_um: self.pitch_at(z),
            }
        };
        prop.propagate(field, &steps_um, &mut index_at, after_step);
        self.scale_frame(field, end, towards_entrance, false);
    }

    /// A propagator on the run's grid (the steps are given to each march).
    fn propagator(&self) -> Result<Propagator> {
        Propagator::new(&self.settings, self.geometry.wavelength_um, self.n0())
    }

    /// The kept window, a sub-grid of the BPM grid at the entrance centred on the axis.
    pub fn window(&self) -> Result<(Grid, usize)> {
        self.settings.grid()?;
        let grid = self.grid_at(0.0);
        let n = ((self.window_um / grid.delta).round() as usize).clamp(2, grid.nx);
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
        for port in 0..self.geometry.ports() {
            self.single_mode_core(port)?;
        }
        Ok(self)
    }

    /// The step-index fibre of port `port`'s core at the single-mode end and its LP01 mode; an
    /// error when the core is too weak for the mode solver to find it.
    fn single_mode_core(&self, port: usize) -> Result<(StepIndexFibre, crate::fibre_modes::LpMode)> {
        let g = &self.geometry;
        let s = g.scale_at(g.length_um);
        let fibre = StepIndexFibre {
            core_radius_um: g.cores[port].radius_um * s,
            core_index: g.core_index,
            cladding_index: g.cladding_index,
            wavelength_um: g.wavelength_um,
        };
        match fibre.guided_modes()?.first() {
            Some(&mode) => Ok((fibre, mode)),
            None => Err(ModelError::Physics(format!(
                "core {port} at the single-mode end (radius {:.3} um, V = {:.3}) guides no mode the solver finds: \
                 widen the cores, raise their index or the taper factor",
                fibre.core_radius_um,
                fibre.v_number()
            ))),
        }
    }

    /// The LP01 field of port `p`'s core at the single-mode end, with unit power on the grid.
    pub fn launch(&self, grid: &Grid, port: usize) -> Result<Field> {
        let g = &self.geometry;
        let s = g.scale_at(g.length_um);
        let core = g.cores[port];
        let (fibre, mode) = self.single_mode_core(port)?;
        let samples = fibre.sample(&mode, grid, core.x_um * s, core.y_um * s);
        let norm = (samples.iter().map(|v| v * v).sum::<f64>() * grid.weight()).sqrt();
        let values: Vec<C64> = samples.iter().map(|v| C64::new(v / norm, 0.0)).collect();
        Ok(Field::from_complex(grid.nx, &values))
    }

    /// Back-propagates one port at `steps` steps; `on_step` is called after every step.
    fn solve_port(&self, port: usize, steps: usize, on_step: &(dyn Fn() + Sync)) -> Result<Solve> {
        let mut prop = self.propagator()?;
        let launch_grid = self.grid_at(self.geometry.length_um);
        let mut field = self.launch(&launch_grid, port)?;
        let mut power_along_z = Vec::with_capacity(steps + 1);
        power_along_z.push(field.norm_sqr() * launch_grid.weight());
        // In the scaled frame the squared norm is the power.
        self.march(&mut prop, &mut field, steps, true, &mut |f| {
            power_along_z.push(f.norm_sqr());
            on_step();
        });
        let (window, offset) = self.window()?;
        let n = launch_grid.nx;
        let mut out = Vec::with_capacity(window.len());
        for iy in 0..window.ny {
            for ix in 0..window.nx {
                let p = (iy + offset) * n + ix + offset;
                out.push(C64::new(field.re[p], -field.im[p]));
            }
        }
        Ok(Solve {
            field: out,
            power_along_z,
        })
    }

    /// Back-propagates one port (every solve); `on_step` is called after every step.
    pub fn propagate_port(&self, port: usize, on_step: &(dyn Fn() + Sync)) -> Result<PortField> {
        self.port_cached(port, None, on_step)
    }

    /// The port amplitudes of an entrance field given on the kept window, by forward propagation
    /// from the entrance to the single-mode end and the overlap with each port's launched LP01
    /// mode. By reciprocity they equal the basis overlaps `<b_p, E>` of a single solve (an
    /// extrapolated basis is not one propagation); this is the check.
    pub fn forward_amplitudes(&self, entrance_field: &[C64]) -> Result<Vec<C64>> {
        let (window, offset) = self.window()?;
        if entrance_field.len() != window.len() {
            return Err(ModelError::Shape {
                origin: "forward propagation".into(),
                array: "entrance field".into(),
                found: vec![entrance_field.len()],
                expected: format!("[{} x {}] on the kept window", window.ny, window.nx),
            });
        }
        let [steps] = self.solve_steps()[..] else {
            return Err(ModelError::Physics(
                "forward propagation checks a single solve: set richardson = false".into(),
            ));
        };
        let mut prop = self.propagator()?;
        let grid = self.grid_at(self.geometry.length_um);
        let mut values = vec![C64::default(); grid.len()];
        for iy in 0..window.ny {
            for ix in 0..window.nx {
                values[(iy + offset) * grid.nx + ix + offset] = entrance_field[iy * window.nx + ix];
            }
        }
        let mut field = Field::from_complex(grid.nx, &values);
        self.march(&mut prop, &mut field, steps, false, &mut |_| {});
        let out = field.to_complex();
        (0..self.geometry.ports())
            .map(|p| {
                let launch = self.launch(&grid, p)?;
                Ok(out.iter().zip(&launch.re).map(|(e, l)| e * l).sum::<C64>() * grid.weight())
            })
            .collect()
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
        let modes = self.extrapolation_modes()?;
        let propagated: Vec<Option<PortField>> = sources
            .par_iter()
            .enumerate()
            .map(|(p, source)| match source {
                None => self.port_with(p, cache_dir, on_step, modes.as_ref()).map(Some),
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
                        ..original.clone()
                    }
                }
            })
            .collect())
    }

    /// Reports a port's steps done without propagating it (read from the cache or mirrored), so a
    /// progress count stays whole.
    fn skip_steps(&self, on_step: &(dyn Fn() + Sync)) {
        for _ in 0..self.steps_per_port() {
            on_step();
        }
    }

    /// One port: each solve from the cache when present there, else computed (and stored there).
    pub fn port_cached(&self, port: usize, cache_dir: Option<&Path>, on_step: &(dyn Fn() + Sync)) -> Result<PortField> {
        self.port_with(port, cache_dir, on_step, self.extrapolation_modes()?.as_ref())
    }

    /// The entrance's guided modes on the kept window when the run extrapolates (the same for
    /// every port).
    fn extrapolation_modes(&self) -> Result<Option<InputBasis>> {
        if !self.settings.richardson {
            return Ok(None);
        }
        let (window, _) = self.window()?;
        Ok(Some(entrance_modes(&self.geometry, &window)?))
    }

    /// One port, extrapolated on `modes` when the run has two solves.
    fn port_with(
        &self,
        port: usize,
        cache_dir: Option<&Path>,
        on_step: &(dyn Fn() + Sync),
        modes: Option<&InputBasis>,
    ) -> Result<PortField> {
        let solves: Vec<Solve> = self
            .solve_steps()
            .into_iter()
            .map(|steps| self.solve_cached(port, steps, cache_dir, on_step))
            .collect::<Result<_>>()?;
        let finest = solves.last().expect("at least one solve");
        let (field, largest_phase_change_rad) = match &solves[..] {
            [one] => (one.field.clone(), None),
            [coarse, fine] => {
                let modes = modes.expect("an extrapolated run has its modes");
                let e = extrapolate(&coarse.field, &fine.field, modes);
                (e.field, Some(e.largest_phase_change_rad))
            }
            _ => unreachable!("one or two solves"),
        };
        Ok(PortField {
            port,
            field,
            largest_phase_change_rad,
            power_along_z: finest.power_along_z.clone(),
            power_at_entrance: solves
                .iter()
                .map(|s| *s.power_along_z.last().expect("the launch"))
                .collect(),
        })
    }

    /// The cache key of one solve: the run at `steps` steps, without extrapolation.
    fn solve_key(&self, steps: usize) -> String {
        BasisRun {
            settings: BpmSettings {
                dz_um: self.geometry.length_um / steps as f64,
                richardson: false,
                ..self.settings
            },
            ..self.clone()
        }
        .cache_key()
    }

    /// One solve of one port, from the cache when present, else computed and stored there.
    fn solve_cached(
        &self,
        port: usize,
        steps: usize,
        cache_dir: Option<&Path>,
        on_step: &(dyn Fn() + Sync),
    ) -> Result<Solve> {
        let Some(dir) = cache_dir else {
            return self.solve_port(port, steps, on_step);
        };
        let path = dir.join(format!("bpm-{}-port{port}.npz", self.solve_key(steps)));
        if let Ok(cached) = read_solve(&path) {
            for _ in 0..steps {
                on_step();
            }
            return Ok(cached);
        }
        let result = self.solve_port(port, steps, on_step)?;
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

/// The shape of the z mesh at `z_um` over a length `length_um`: the local step over `dz_um`. The
/// steps shrink to `END_STEP` over the last `END_RAMP_UM` at either end: there a run's first and
/// last y factors (half a step of Crank-Nicolson) differ from the square root of a whole one by
/// an error odd in dz (a launched mode at the paper's 50 um loses 1 % of its power to it), which
/// small end steps make negligible and an extrapolation in dz could not cancel.
fn mesh_shape(length_um: f64, z_um: f64) -> f64 {
    let from_end = z_um.min(length_um - z_um).max(0.0);
    (END_STEP + from_end / END_RAMP_UM).min(1.0)
}

/// `int dz / shape` from 0 to each of 65,536 sample boundaries over the length (midpoint rule):
/// the mesh's coordinate, which its steps divide evenly.
fn mesh_coordinate(length_um: f64) -> Vec<f64> {
    let samples = 65_536;
    let dz = length_um / samples as f64;
    let mut xi = Vec::with_capacity(samples + 1);
    xi.push(0.0);
    for i in 0..samples {
        let z = (i as f64 + 0.5) * dz;
        xi.push(xi[i] + dz / mesh_shape(length_um, z));
    }
    xi
}

/// Steps of a mesh over `length_um` whose step away from the ends is `dz_um`.
pub fn mesh_steps(length_um: f64, dz_um: f64) -> usize {
    let xi = mesh_coordinate(length_um);
    (xi[xi.len() - 1] / dz_um).round().max(1.0) as usize
}

/// The boundaries of a z mesh of `steps` steps over `length_um`, from 0: equal steps of the mesh's
/// coordinate (steps of `dz` away from the ends, an eighth of it at the ends), so that twice the
/// steps halve every step.
pub fn z_mesh_um(length_um: f64, steps: usize) -> Vec<f64> {
    let xi = mesh_coordinate(length_um);
    let total = xi[xi.len() - 1];
    let dz = length_um / (xi.len() - 1) as f64;
    let mut out = Vec::with_capacity(steps + 1);
    let mut i = 0;
    for k in 0..=steps {
        let target = total * k as f64 / steps as f64;
        while i + 2 < xi.len() && xi[i + 1] < target {
            i += 1;
        }
        let t = ((target - xi[i]) / (xi[i + 1] - xi[i])).clamp(0.0, 1.0);
        out.push((i as f64 + t) * dz);
    }
    out[0] = 0.0;
    out[steps] = length_um;
    out
}

fn read_solve(path: &Path) -> Result<Solve> {
    let mut npz = NpzReader::open(path)?;
    let field: Array<C64> = npz.required("field", "complex128 [ny, nx]")?;
    let power: Array<f64> = npz.required("power_along_z", "float64 [steps + 1]")?;
    Ok(Solve {
        field: field.data,
        power_along_z: power.data,
    })
}

/// Writes a basis file: `fields` complex128 `[N, ny, nx]`, `x_um`, `y_um` float64 (pixel
/// centres), and `power_along_z` float64 `[N, steps + 1]` (the finest solve's) with `z_um`
/// float64 `[steps + 1]`, the distance from the entrance ([`BasisRun::power_z_um`]: from the
/// single-mode end, where the power is 1, to 0).
pub fn save_basis(path: &Path, window: &Grid, ports: &[PortField], power_z_um: &[f64]) -> Result<()> {
    let mut out = NpzOut::create(path)?;
    let fields: Vec<C64> = ports.iter().flat_map(|p| p.field.iter().copied()).collect();
    out.add("fields", &[ports.len(), window.ny, window.nx], &fields)?;
    out.add("x_um", &[window.nx], &window.xs())?;
    out.add("y_um", &[window.ny], &window.ys())?;
    let steps = power_z_um.len();
    if let Some(p) = ports.iter().find(|p| p.power_along_z.len() != steps) {
        return Err(ModelError::Shape {
            origin: path.display().to_string(),
            array: format!("power_along_z of port {}", p.port),
            found: vec![p.power_along_z.len()],
            expected: format!("[{steps}], one value at each z_um"),
        });
    }
    let power: Vec<f64> = ports.iter().flat_map(|p| p.power_along_z.iter().copied()).collect();
    out.add("power_along_z", &[ports.len(), steps], &power)?;
    out.add("z_um", &[steps], power_z_um)?;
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
    InputBasis::new(grid, fields.data, labels).map_err(|e| e.with_origin(&origin))
}

/// Default cache folder: `$LANTERN_CACHE_DIR`, else `$HOME/.cache/lantern`.
pub fn default_cache_dir() -> Option<PathBuf> {
    std::env::var_os("LANTERN_CACHE_DIR")
        .map(PathBuf::from)
        .or_else(|| std::env::var_os("HOME").map(|h| PathBuf::from(h).join(".cache/lantern")))
}
