//! Pupil apertures.

use crate::grid::Grid;

/// Circular aperture of diameter `diameter` centred on the origin: 1 where the pixel centre is
/// within the circle (`x^2 + y^2 <= (D/2)^2`), else 0, as hcipy's `make_circular_aperture`.
pub fn circular_aperture(grid: &Grid, diameter: f64) -> Vec<f64> {
    let r2 = 0.25 * diameter * diameter;
    grid.evaluate(|x, y| if x * x + y * y <= r2 { 1.0 } else { 0.0 })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn area_converges_to_disk_area() {
        let g = Grid::cell_centred(512, 1.0);
        let a: f64 = circular_aperture(&g, 1.0).iter().sum::<f64>() * g.weight();
        assert!((a - std::f64::consts::PI / 4.0).abs() < 2e-4, "{a}");
    }
}
