//! A modal deformable mirror whose influence functions are Zernike modes (the paper's
//! 20 x 20-actuator DM "defined in modal space over the Zernike modes": about 300 modes).
//! Commands are the wavefront it adds in radians per mode (unit-RMS Zernikes, Noll 2 onwards:
//! piston is invisible to every sensor).

use lantern_model::zernike::ZernikeBasis;
use rayon::prelude::*;

use crate::error::{Result, parameter_error};
use crate::pupil::Pupil;

/// First Noll index the mirror drives (tip).
pub const FIRST_NOLL: usize = 2;

lantern_model::multiversion! {
    /// `y += a x`.
    fn axpy_f32(y: &mut [f32], a: f32, x: &[f32]) => axpy_kernel
}

#[inline(always)]
fn axpy_kernel<const FMA: bool>(y: &mut [f32], a: f32, x: &[f32]) {
    for (s, &z) in y.iter_mut().zip(x) {
        *s = if FMA { z.mul_add(a, *s) } else { *s + a * z };
    }
}

/// Zernike influence functions sampled on the pupil's active pixels.
#[derive(Debug, Clone)]
pub struct ModalDm {
    n_modes: usize,
    /// `[K x A]`, mode-major over the `A` active pixels, single precision: the sum over 300
    /// modes is memory bound and float32 keeps it 2x faster at 1e-7 relative error.
    modes_active: Vec<f32>,
    active: Vec<usize>,
    pixels: usize,
}

impl ModalDm {
    /// The modes Noll 2 .. `n_modes + 1` on `pupil`.
    pub fn new(pupil: &Pupil, n_modes: usize) -> Result<Self> {
        if n_modes == 0 || n_modes > 2000 {
            return Err(parameter_error("dm", "modes", n_modes, "1 to 2000"));
        }
        let basis = ZernikeBasis::noll_range(&pupil.grid, pupil.spec.diameter_m, FIRST_NOLL, n_modes)?;
        let modes_active = (0..n_modes)
            .flat_map(|k| pupil.active.iter().map(move |&p| (k, p)))
            .map(|(k, p)| basis.mode(k)[p] as f32)
            .collect();
        Ok(Self {
            n_modes,
            modes_active,
            active: pupil.active.clone(),
            pixels: pupil.amplitude.len(),
        })
    }

    /// Number of modes (commands).
    pub fn n_modes(&self) -> usize {
        self.n_modes
    }

    /// Noll indices of the modes.
    pub fn nolls(&self) -> std::ops::Range<usize> {
        FIRST_NOLL..FIRST_NOLL + self.n_modes
    }

    /// Mirror phase `sum_k c_k Z_k` (radians) on the whole pupil grid (zero outside).
    pub fn phase_into(&self, commands: &[f64], phase: &mut [f64]) {
        assert_eq!(commands.len(), self.n_modes, "DM commands");
        assert_eq!(phase.len(), self.pixels, "DM phase grid");
        let a = self.active.len();
        const CHUNK: usize = 1024;
        let mut on_active = vec![0.0f64; a];
        on_active.par_chunks_mut(CHUNK).enumerate().for_each(|(chunk, out)| {
            let start = chunk * CHUNK;
            let mut acc = vec![0.0f32; out.len()];
            for (k, &c) in commands.iter().enumerate() {
                if c != 0.0 {
                    axpy_f32(
                        &mut acc,
                        c as f32,
                        &self.modes_active[k * a + start..k * a + start + out.len()],
                    );
                }
            }
            for (o, s) in out.iter_mut().zip(acc) {
                *o = s as f64;
            }
        });
        phase.fill(0.0);
        for (&p, v) in self.active.iter().zip(on_active) {
            phase[p] = v;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pupil::TelescopeSpec;
    use lantern_model::zernike::zernike;

    #[test]
    fn phase_is_the_weighted_sum_of_zernikes() {
        let pupil = Pupil::new(TelescopeSpec {
            pupil_pixels: 32,
            ..TelescopeSpec::default()
        })
        .unwrap();
        let dm = ModalDm::new(&pupil, 20).unwrap();
        let commands: Vec<f64> = (0..20).map(|k| 0.1 * k as f64 - 0.7).collect();
        let mut phase = vec![0.0; pupil.amplitude.len()];
        dm.phase_into(&commands, &mut phase);
        let d = pupil.spec.diameter_m;
        for (i, &p) in phase.iter().enumerate() {
            let (x, y) = (pupil.grid.x(i % 32), pupil.grid.y(i / 32));
            let want: f64 = if pupil.amplitude[i] > 0.0 {
                commands
                    .iter()
                    .enumerate()
                    .map(|(k, c)| c * zernike(k + 2, d, x, y))
                    .sum()
            } else {
                0.0
            };
            assert!((p - want).abs() < 1e-5, "pixel {i}: {p} vs {want}");
        }
    }

    #[test]
    fn refuses_no_modes() {
        let pupil = Pupil::new(TelescopeSpec::default()).unwrap();
        assert!(ModalDm::new(&pupil, 0).is_err());
    }
}
