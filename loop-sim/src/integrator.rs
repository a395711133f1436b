//! The leaky integrator that drives the DM: `d_{n+1} = leak d_n + gain e_n`, `e_n` the residual
//! wavefront estimated at frame `n` (radians per mode); the command reaches the mirror at the
//! next frame (one frame of delay).

/// Integrator state: the DM commands.
#[derive(Debug, Clone)]
pub struct LeakyIntegrator {
    pub gain: f64,
    pub leak: f64,
    commands: Vec<f64>,
}

impl LeakyIntegrator {
    /// At rest (flat mirror) on `n` modes.
    pub fn new(gain: f64, leak: f64, n: usize) -> Self {
        Self {
            gain,
            leak,
            commands: vec![0.0; n],
        }
    }

    /// The commands now on the mirror.
    pub fn commands(&self) -> &[f64] {
        &self.commands
    }

    /// Adds `rad` to the command of `mode`.
    pub fn nudge(&mut self, mode: usize, rad: f64) {
        self.commands[mode] += rad;
    }

    /// Integrates the residual estimate `error`.
    pub fn update(&mut self, error: &[f64]) {
        assert_eq!(error.len(), self.commands.len(), "integrator input");
        for (d, e) in self.commands.iter_mut().zip(error) {
            *d = self.leak * *d + self.gain * e;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn static_error_converges_to_the_leaky_fixed_point() {
        // With a constant plant d_true and e = d_true - d, the fixed point is
        // d = gain d_true / (1 - leak + gain).
        let mut integrator = LeakyIntegrator::new(0.3, 0.999, 1);
        for _ in 0..2000 {
            let e = [1.0 - integrator.commands()[0]];
            integrator.update(&e);
        }
        let want = 0.3 / (1.0 - 0.999 + 0.3);
        assert!((integrator.commands()[0] - want).abs() < 1e-12);
    }
}
