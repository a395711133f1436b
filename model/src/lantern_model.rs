//! The collapsed lantern forward model and its exact derivatives.
//!
//! With pupil amplitude `a`, modes `Z_m` (radians per unit coefficient) and the linear
//! pupil-to-ports operator `T = A B` (`B` the projection of the focal field on the input basis,
//! normalised so that the flat pupil carries unit power, `A` the propagation matrix):
//!
//! - `u = a exp(i phi)`, `phi = sum_m c_m Z_m`; port amplitudes `v = T u`; intensities `y = |v|^2`;
//! - Jacobian `dy_n / dc_m = -2 Im(conj(v_n) sum_k T_nk u_k Z_mk)` (from `du / dc_m = i Z_m u`);
//! - misfit `chi = 1/2 sum_n w_n (y_n - d_n)^2`, gradient `J^T (w (y - d))` in one adjoint pass;
//! - Gauss-Newton matrix `J^T W J`, and Jacobian-vector products.
//!
//! Only pupil pixels with non-zero amplitude enter the sums, and the operators are laid out for
//! the vectorised kernels of [`crate::port_kernels`]; the gradient and the products are formed
//! from the Jacobian, whose cost is a small multiple of one evaluation.

use num_complex::Complex64 as C64;
use rayon::prelude::*;

use crate::error::{ModelError, Result};
use crate::port_kernels::PortLayout;
use crate::propagation;
use crate::simd::{LANES, madd, multiversion};
use crate::sincos::sin_cos_kernel;

/// The collapsed forward model of a lantern behind its injection optics.
#[derive(Debug, Clone)]
pub struct LanternModel {
    pupil_pixels: usize,
    n_ports: usize,
    n_modes: usize,
    pupil_amplitude: Vec<f64>,
    modes: Vec<f64>,
    to_basis: Vec<C64>,
    propagation: Vec<C64>,
    wavelength_m: Option<f64>,
    /// Flat indices of the pupil pixels with non-zero amplitude.
    active: Vec<usize>,
    /// `[M x K]` modes on the active pixels, `K` padded to a multiple of 8 with zeros.
    modes_active: Vec<f64>,
    /// `T_nk a_k` on the active pixels.
    ports: PortLayout,
    /// `B_nk a_k` on the active pixels.
    basis: PortLayout,
}

/// Scratch buffers for one evaluation, so that hot loops do not allocate.
#[derive(Debug, Clone)]
pub struct Workspace {
    phase: Vec<f64>,
    cos: Vec<f64>,
    sin: Vec<f64>,
    /// Port (or basis) amplitudes.
    amplitudes: Vec<C64>,
    /// Whether the buffers hold a forward pass to the ports ([`LanternModel::port_amplitudes_with`]).
    evaluated: bool,
}

fn shape_error(array: &str, found: Vec<usize>, expected: String) -> ModelError {
    ModelError::Shape {
        origin: "lantern model".into(),
        array: array.into(),
        found,
        expected,
    }
}

multiversion! {
    /// `phase = sum_m c_m Z_m`, then its cosine and sine.
    fn phasor_dispatch(modes: &[f64], coefficients: &[f64], phase: &mut [f64], cos: &mut [f64], sin: &mut [f64]) => phasor_kernel
}

#[inline(always)]
fn phasor_kernel<const FMA: bool>(
    modes: &[f64],
    coefficients: &[f64],
    phase: &mut [f64],
    cos: &mut [f64],
    sin: &mut [f64],
) {
    phase.fill(0.0);
    for (z, &c) in modes.chunks_exact(phase.len()).zip(coefficients) {
        for (p, z) in phase.iter_mut().zip(z) {
            *p = madd::<FMA>(c, *z, *p);
        }
    }
    sin_cos_kernel::<FMA>(phase, cos, sin);
}

impl LanternModel {
    /// A model from its parts: pupil amplitude `[P x P]`, modes `[M x P x P]`, basis projection
    /// `[N x P*P]` and propagation matrix `[N x N]`, all row-major and finite.
    pub fn new(
        pupil_pixels: usize,
        pupil_amplitude: Vec<f64>,
        modes: Vec<f64>,
        to_basis: Vec<C64>,
        propagation: Vec<C64>,
        wavelength_m: Option<f64>,
    ) -> Result<Self> {
        let pixels = pupil_pixels * pupil_pixels;
        if pupil_pixels == 0 || pupil_amplitude.len() != pixels {
            return Err(shape_error(
                "pupil_amplitude",
                vec![pupil_amplitude.len()],
                format!("[{pupil_pixels}, {pupil_pixels}]"),
            ));
        }
        if modes.len() % pixels != 0 || modes.is_empty() {
            return Err(shape_error(
                "modes",
                vec![modes.len()],
                format!("[M, {pupil_pixels}, {pupil_pixels}] with M >= 1"),
            ));
        }
        if to_basis.len() % pixels != 0 || to_basis.is_empty() {
            return Err(shape_error(
                "to_ports",
                vec![to_basis.len()],
                format!("[N, {pixels}] with N >= 1"),
            ));
        }
        let n_ports = to_basis.len() / pixels;
        if propagation.len() != n_ports * n_ports {
            return Err(shape_error(
                "propagation",
                vec![propagation.len()],
                format!("[{n_ports}, {n_ports}]"),
            ));
        }
        crate::error::require_finite("lantern model", "pupil_amplitude", &pupil_amplitude)?;
        crate::error::require_finite("lantern model", "modes", &modes)?;
        for (name, op) in [("to_ports", &to_basis), ("propagation", &propagation)] {
            if let Some(index) = op.iter().position(|z| !(z.re.is_finite() && z.im.is_finite())) {
                return Err(ModelError::NonFinite {
                    origin: "lantern model".into(),
                    array: name.into(),
                    index,
                });
            }
        }
        if let Some(w) = wavelength_m
            && !(w.is_finite() && w > 0.0)
        {
            return Err(ModelError::Parameter {
                name: "wavelength_m",
                value: w,
                expected: "a finite wavelength > 0".into(),
            });
        }
        let active: Vec<usize> = (0..pixels).filter(|&p| pupil_amplitude[p] != 0.0).collect();
        if active.is_empty() {
            return Err(ModelError::Physics("the pupil amplitude is zero everywhere".into()));
        }
        let n_modes = modes.len() / pixels;
        let padded = active.len().div_ceil(LANES) * LANES;
        let mut modes_active = vec![0.0; n_modes * padded];
        for m in 0..n_modes {
            for (k, &p) in active.iter().enumerate() {
                modes_active[m * padded + k] = modes[m * pixels + p];
            }
        }
        let to_ports = propagate(&propagation, &to_basis, n_ports, pixels);
        let ports = PortLayout::new(&to_ports, n_ports, pixels, &active, &pupil_amplitude);
        let basis = PortLayout::new(&to_basis, n_ports, pixels, &active, &pupil_amplitude);
        Ok(Self {
            pupil_pixels,
            n_ports,
            n_modes,
            pupil_amplitude,
            modes,
            to_basis,
            propagation,
            wavelength_m,
            active,
            modes_active,
            ports,
            basis,
        })
    }

    /// A model whose pupil-to-ports operator is given directly (`A` the identity), as read from
    /// a lantern-model file.
    pub fn from_ports(
        pupil_pixels: usize,
        pupil_amplitude: Vec<f64>,
        modes: Vec<f64>,
        to_ports: Vec<C64>,
        wavelength_m: Option<f64>,
    ) -> Result<Self> {
        let pixels = (pupil_pixels * pupil_pixels).max(1);
        let n = to_ports.len() / pixels;
        Self::new(
            pupil_pixels,
            pupil_amplitude,
            modes,
            to_ports,
            propagation::identity(n),
            wavelength_m,
        )
    }

    /// The same optics followed by a linear map `matrix` `[R x N]` of the port amplitudes (a
    /// fitted `N' x K` propagation matrix behind a `K`-element basis): `to_ports = matrix T`.
    pub fn followed_by(&self, matrix: &[C64], rows: usize) -> Result<Self> {
        let (n, pixels) = (self.n_ports, self.pupil_pixels * self.pupil_pixels);
        if rows == 0 || matrix.len() != rows * n {
            return Err(shape_error("propagation", vec![matrix.len()], format!("[{rows}, {n}]")));
        }
        let mut t = vec![C64::default(); rows * pixels];
        crate::dense::matmul_c64(
            &mut t,
            matrix,
            crate::dense::Conj::No,
            &self.to_ports(),
            (rows, n, pixels),
            C64::new(1.0, 0.0),
        );
        Self::from_ports(
            self.pupil_pixels,
            self.pupil_amplitude.clone(),
            self.modes.clone(),
            t,
            self.wavelength_m,
        )
    }

    /// The same pupil-to-ports operator sensing other modes `[M' x P x P]` (say, higher-order
    /// content beyond the modes a model was built with).
    pub fn with_modes(&self, modes: Vec<f64>) -> Result<Self> {
        Self::new(
            self.pupil_pixels,
            self.pupil_amplitude.clone(),
            modes,
            self.to_basis.clone(),
            self.propagation.clone(),
            self.wavelength_m,
        )
    }

    /// The same optics sensing only its first `m` modes (a model fitted on Noll 2..19 read as the
    /// paper's 9); refused unless `1 <= m <= M`.
    pub fn with_first_modes(&self, m: usize) -> Result<Self> {
        if m == 0 || m > self.n_modes() {
            return Err(ModelError::Parameter {
                name: "sensed modes",
                value: m as f64,
                expected: format!("1 to the model's {}", self.n_modes()),
            });
        }
        self.with_modes(self.modes()[..m * self.pupil_pixels * self.pupil_pixels].to_vec())
    }

    /// The same optics with another propagation matrix (as fitted by characterization).
    pub fn with_propagation(&self, propagation: Vec<C64>) -> Result<Self> {
        Self::new(
            self.pupil_pixels,
            self.pupil_amplitude.clone(),
            self.modes.clone(),
            self.to_basis.clone(),
            propagation,
            self.wavelength_m,
        )
    }

    /// The same pupil-to-ports operator sensing the Zernikes Noll 2..=`last_noll` (hcipy's, unit
    /// RMS over the pupil), for a model whose `M` modes are Noll 2..=M+1 as `lantern model build`
    /// makes them: screens with content beyond the modes it was built with.
    pub fn with_zernikes_through(&self, last_noll: usize) -> Result<Self> {
        let nolls: Vec<usize> = (2..=last_noll.max(1)).collect();
        if nolls.len() < self.n_modes {
            return Err(ModelError::Parameter {
                name: "last Noll index",
                value: last_noll as f64,
                expected: format!("at least {} (the model's {} modes)", self.n_modes + 1, self.n_modes),
            });
        }
        let grid = crate::grid::Grid::cell_centred(self.pupil_pixels, 1.0);
        let zernikes = crate::zernike::ZernikeBasis::new(&grid, 1.0, &nolls)?.values;
        let same = self.modes.iter().zip(&zernikes).all(|(a, b)| (a - b).abs() <= 1e-9);
        if !same {
            return Err(ModelError::Physics(format!(
                "the model's modes are not the Zernikes Noll 2..{} on its pupil, so higher Noll modes cannot follow them",
                self.n_modes + 1
            )));
        }
        self.with_modes(zernikes)
    }

    /// Number of ports `N`.
    pub fn n_ports(&self) -> usize {
        self.n_ports
    }

    /// Number of modes `M`.
    pub fn n_modes(&self) -> usize {
        self.n_modes
    }

    /// Pupil pixels along a side, `P`.
    pub fn pupil_pixels(&self) -> usize {
        self.pupil_pixels
    }

    /// Modes on the active pixels `[M x K]` (`K` padded to a multiple of 8 with zeros).
    pub(crate) fn modes_active(&self) -> &[f64] {
        &self.modes_active
    }

    /// The adjoint of the pupil-to-ports operator on the active pixels:
    /// `out[k] = sum_n conj(T_nk a_k) v_n` (`out` padded like the modes).
    pub fn adjoint_ports(&self, v: &[C64], out: &mut [C64]) {
        self.ports.adjoint(v, out);
    }

    /// Flat indices of the pupil pixels with non-zero amplitude, in the order of the modes'.
    pub(crate) fn active(&self) -> &[usize] {
        &self.active
    }

    /// Pupil pixels with non-zero amplitude.
    pub fn active_pixels(&self) -> usize {
        self.active.len()
    }

    /// Pupil amplitude `[P x P]`.
    pub fn pupil_amplitude(&self) -> &[f64] {
        &self.pupil_amplitude
    }

    /// Modes `[M x P x P]`, radians per unit coefficient.
    pub fn modes(&self) -> &[f64] {
        &self.modes
    }

    /// Propagation matrix `A` `[N x N]`.
    pub fn propagation(&self) -> &[C64] {
        &self.propagation
    }

    /// Projection on the input basis `B` `[N x P*P]` (unit-power normalisation included).
    pub fn to_basis(&self) -> &[C64] {
        &self.to_basis
    }

    /// Wavelength, when known.
    pub fn wavelength_m(&self) -> Option<f64> {
        self.wavelength_m
    }

    /// The pupil-to-ports operator `T = A B` `[N x P*P]`.
    pub fn to_ports(&self) -> Vec<C64> {
        let (n, pixels) = (self.n_ports, self.pupil_pixels * self.pupil_pixels);
        let mut t = vec![C64::default(); n * pixels];
        crate::dense::matmul_c64(
            &mut t,
            &self.propagation,
            crate::dense::Conj::No,
            &self.to_basis,
            (n, n, pixels),
            C64::new(1.0, 0.0),
        );
        t
    }

    /// Fresh scratch buffers for this model.
    pub fn workspace(&self) -> Workspace {
        let k = self.ports.pixels;
        Workspace {
            phase: vec![0.0; k],
            cos: vec![0.0; k],
            sin: vec![0.0; k],
            amplitudes: vec![C64::default(); self.n_ports],
            evaluated: false,
        }
    }

    /// Checks a coefficient vector's length and finiteness.
    pub fn check_coefficients(&self, coefficients: &[f64]) -> Result<()> {
        if coefficients.len() != self.n_modes {
            return Err(shape_error(
                "coefficients",
                vec![coefficients.len()],
                format!("[{}] (the model's modes)", self.n_modes),
            ));
        }
        crate::error::require_finite("lantern model", "coefficients", coefficients)
    }

    /// Pupil field `a exp(i sum c_m Z_m)` on all `P x P` pixels.
    pub fn pupil_field(&self, coefficients: &[f64]) -> Vec<C64> {
        let pixels = self.pupil_pixels * self.pupil_pixels;
        (0..pixels)
            .map(|p| {
                let phase: f64 = (0..self.n_modes)
                    .map(|m| coefficients[m] * self.modes[m * pixels + p])
                    .sum();
                C64::from_polar(self.pupil_amplitude[p], phase)
            })
            .collect()
    }

    /// `cos phi`, `sin phi` on the active pixels into `ws`.
    fn phasor(&self, coefficients: &[f64], ws: &mut Workspace) {
        phasor_dispatch(
            &self.modes_active,
            coefficients,
            &mut ws.phase,
            &mut ws.cos,
            &mut ws.sin,
        );
    }

    /// Port amplitudes `T u` for the given coefficients (in `ws`, returned as a slice).
    pub fn port_amplitudes_with<'w>(&self, coefficients: &[f64], ws: &'w mut Workspace) -> &'w [C64] {
        self.phasor(coefficients, ws);
        self.ports.apply(&ws.cos, &ws.sin, &mut ws.amplitudes);
        ws.evaluated = true;
        &ws.amplitudes
    }

    /// Fitting-basis coordinates `B u` of the focal field (before the propagation matrix).
    pub fn basis_coordinates(&self, coefficients: &[f64]) -> Vec<C64> {
        let mut ws = self.workspace();
        self.phasor(coefficients, &mut ws);
        self.basis.apply(&ws.cos, &ws.sin, &mut ws.amplitudes);
        ws.amplitudes.clone()
    }

    /// Port intensities into `out` (`N`), allocation-free.
    pub fn intensities_into(&self, coefficients: &[f64], out: &mut [f64], ws: &mut Workspace) {
        let v = self.port_amplitudes_with(coefficients, ws);
        for (o, z) in out.iter_mut().zip(v) {
            *o = z.norm_sqr();
        }
    }

    /// Port intensities, fractions of the power entering the focal plane.
    pub fn intensities(&self, coefficients: &[f64]) -> Vec<f64> {
        let mut out = vec![0.0; self.n_ports];
        self.intensities_into(coefficients, &mut out, &mut self.workspace());
        out
    }

    /// Intensities of many coefficient vectors `[S x M]` -> `[S x N]`, in parallel.
    pub fn intensities_batch(&self, coefficients: &[f64]) -> Vec<f64> {
        let (m, n) = (self.n_modes, self.n_ports);
        let mut out = vec![0.0; coefficients.len() / m * n];
        out.par_chunks_mut(n)
            .zip(coefficients.par_chunks(m))
            .for_each_init(|| self.workspace(), |ws, (o, c)| self.intensities_into(c, o, ws));
        out
    }

    /// Intensities and the Jacobian `J[n * M + m] = dy_n / dc_m` into the given buffers.
    pub fn jacobian_into(
        &self,
        coefficients: &[f64],
        intensities: &mut [f64],
        jacobian: &mut [f64],
        ws: &mut Workspace,
    ) {
        self.port_amplitudes_with(coefficients, ws);
        self.jacobian_at_workspace(ws, intensities, jacobian);
    }

    /// Intensities and the Jacobian at the coefficients `ws` was last evaluated at by this model
    /// (`intensities_into`, `port_amplitudes_with` or `jacobian_into`), without repeating the
    /// forward pass: an iterative solver that accepts a trial point it has just evaluated gets
    /// its Jacobian for the cost of the Jacobian alone.
    pub fn jacobian_at_workspace(&self, ws: &Workspace, intensities: &mut [f64], jacobian: &mut [f64]) {
        debug_assert!(
            ws.evaluated,
            "jacobian_at_workspace needs a forward pass in the workspace"
        );
        for (y, v) in intensities.iter_mut().zip(&ws.amplitudes) {
            *y = v.norm_sqr();
        }
        self.ports
            .jacobian(&self.modes_active, &ws.cos, &ws.sin, &ws.amplitudes, jacobian);
    }

    /// Intensities and the Jacobian `[N x M]`.
    pub fn jacobian(&self, coefficients: &[f64]) -> (Vec<f64>, Vec<f64>) {
        let mut y = vec![0.0; self.n_ports];
        let mut j = vec![0.0; self.n_ports * self.n_modes];
        self.jacobian_into(coefficients, &mut y, &mut j, &mut self.workspace());
        (y, j)
    }

    /// Jacobian-vector product `J delta`, with the intensities.
    pub fn jacobian_times(&self, coefficients: &[f64], delta: &[f64]) -> (Vec<f64>, Vec<f64>) {
        let (y, j) = self.jacobian(coefficients);
        let m = self.n_modes;
        let jd = j
            .chunks_exact(m)
            .map(|row| row.iter().zip(delta).map(|(a, b)| a * b).sum())
            .collect();
        (y, jd)
    }

    /// Weighted least-squares misfit `1/2 sum w (y - d)^2` and its gradient `J^T (w (y - d))`.
    pub fn misfit_gradient(
        &self,
        coefficients: &[f64],
        measured: &[f64],
        weights: &[f64],
        ws: &mut Workspace,
    ) -> (f64, Vec<f64>) {
        let (n, m) = (self.n_ports, self.n_modes);
        let mut y = vec![0.0; n];
        let mut j = vec![0.0; n * m];
        self.jacobian_into(coefficients, &mut y, &mut j, ws);
        let mut misfit = 0.0;
        let mut gradient = vec![0.0; m];
        for i in 0..n {
            let r = y[i] - measured[i];
            misfit += 0.5 * weights[i] * r * r;
            for (g, jk) in gradient.iter_mut().zip(&j[i * m..(i + 1) * m]) {
                *g += weights[i] * r * jk;
            }
        }
        (misfit, gradient)
    }

    /// Gauss-Newton normal matrix `J^T W J` `[M x M]` with the Jacobian `[N x M]`.
    pub fn gauss_newton(&self, coefficients: &[f64], weights: &[f64]) -> (Vec<f64>, Vec<f64>) {
        let (n, m) = (self.n_ports, self.n_modes);
        let (_, j) = self.jacobian(coefficients);
        let mut normal = vec![0.0; m * m];
        for a in 0..m {
            for b in a..m {
                let v: f64 = (0..n).map(|i| weights[i] * j[i * m + a] * j[i * m + b]).sum();
                normal[a * m + b] = v;
                normal[b * m + a] = v;
            }
        }
        (j, normal)
    }

    /// Intensities and their derivative with respect to the propagation matrix at the given
    /// coefficients (see [`propagation::intensities_and_gradient`]).
    pub fn propagation_gradient(&self, coefficients: &[f64]) -> (Vec<f64>, Vec<C64>) {
        propagation::intensities_and_gradient(&self.propagation, &self.basis_coordinates(coefficients))
    }

    /// Total flat-wavefront power coupled into the ports.
    pub fn flat_throughput(&self) -> f64 {
        self.intensities(&vec![0.0; self.n_modes]).iter().sum()
    }
}

/// `A B` for `A` `[n x n]` and `B` `[n x pixels]`, row-major.
fn propagate(a: &[C64], b: &[C64], n: usize, pixels: usize) -> Vec<C64> {
    let mut t = vec![C64::default(); n * pixels];
    crate::dense::matmul_c64(&mut t, a, crate::dense::Conj::No, b, (n, n, pixels), C64::new(1.0, 0.0));
    t
}
