//! Regular two-dimensional sampling grids (where a field lives, apart from what it holds).
//!
//! Arrays on a grid are row-major `[y][x]`: sample `(iy, ix)` is at flat index `iy * nx + ix`.

/// A regular Cartesian grid of `nx` by `ny` pixels of pitch `delta` (square pixels), in any
/// length unit (metres for pupils, micrometres for focal planes).
#[derive(Debug, Clone, PartialEq)]
pub struct Grid {
    pub nx: usize,
    pub ny: usize,
    /// Pixel pitch.
    pub delta: f64,
    /// Centre of pixel `ix = 0`.
    pub x0: f64,
    /// Centre of pixel `iy = 0`.
    pub y0: f64,
}

impl Grid {
    /// Cell-centred square grid of `n` pixels spanning exactly `extent`, as hcipy's
    /// `make_pupil_grid(n, extent)`: pixel centres at `(i + 0.5) * extent / n - extent / 2`.
    pub fn cell_centred(n: usize, extent: f64) -> Self {
        let delta = extent / n as f64;
        let x0 = 0.5 * delta - 0.5 * extent;
        Self {
            nx: n,
            ny: n,
            delta,
            x0,
            y0: x0,
        }
    }

    /// Square grid of `n` pixels of pitch `delta` that holds the origin as a pixel centre for
    /// even `n` (centres at `(i - n/2) * delta`) and is symmetric for odd `n`, as hcipy's
    /// `make_focal_grid`.
    pub fn with_origin(n: usize, delta: f64) -> Self {
        let zero = delta * (-(n as f64) / 2.0 + (n % 2) as f64 * 0.5);
        Self {
            nx: n,
            ny: n,
            delta,
            x0: zero,
            y0: zero,
        }
    }

    /// hcipy's `make_focal_grid(q, num_airy, spatial_resolution)`: `2 q num_airy` pixels of
    /// pitch `spatial_resolution / q`, holding the origin.
    pub fn focal(q: f64, num_airy: f64, spatial_resolution: f64) -> Self {
        let n = (2.0 * num_airy * q) as usize;
        Self::with_origin(n, spatial_resolution / q)
    }

    /// Number of pixels.
    pub fn len(&self) -> usize {
        self.nx * self.ny
    }

    /// True for a grid without pixels.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Area of one pixel (the quadrature weight of every sample).
    pub fn weight(&self) -> f64 {
        self.delta * self.delta
    }

    /// x coordinate of pixel column `ix`.
    pub fn x(&self, ix: usize) -> f64 {
        self.x0 + ix as f64 * self.delta
    }

    /// y coordinate of pixel row `iy`.
    pub fn y(&self, iy: usize) -> f64 {
        self.y0 + iy as f64 * self.delta
    }

    /// x coordinates of all columns.
    pub fn xs(&self) -> Vec<f64> {
        (0..self.nx).map(|i| self.x(i)).collect()
    }

    /// y coordinates of all rows.
    pub fn ys(&self) -> Vec<f64> {
        (0..self.ny).map(|i| self.y(i)).collect()
    }

    /// Evaluates `f(x, y)` at every pixel centre, row-major.
    pub fn evaluate<T>(&self, mut f: impl FnMut(f64, f64) -> T) -> Vec<T> {
        let mut out = Vec::with_capacity(self.len());
        for iy in 0..self.ny {
            let y = self.y(iy);
            for ix in 0..self.nx {
                out.push(f(self.x(ix), y));
            }
        }
        out
    }

    /// Same grid with every length multiplied by `factor`.
    pub fn scaled(&self, factor: f64) -> Self {
        Self {
            nx: self.nx,
            ny: self.ny,
            delta: self.delta * factor,
            x0: self.x0 * factor,
            y0: self.y0 * factor,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cell_centred_grid_matches_hcipy_pupil_grid() {
        let g = Grid::cell_centred(64, 10.0);
        assert!((g.delta - 0.15625).abs() < 1e-15);
        assert!((g.x(0) - (0.5 * 0.15625 - 5.0)).abs() < 1e-15);
        assert!((g.x(63) + g.x(0)).abs() < 1e-14, "symmetric about 0");
    }

    #[test]
    fn focal_grid_holds_origin_like_hcipy() {
        let g = Grid::focal(4.0, 16.0, 1.0);
        assert_eq!(g.nx, 128);
        assert_eq!(g.x(64), 0.0);
        assert!((g.x(0) + 16.0).abs() < 1e-14);
        let odd = Grid::with_origin(5, 1.0);
        assert!((odd.x(0) + 2.0).abs() < 1e-15 && odd.x(2).abs() < 1e-15);
    }
}
