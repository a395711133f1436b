//! Pupil apertures.

use crate::grid::Grid;

/// Circular aperture of diameter `diameter` centred on the origin: 1 where the pixel centre is
/// within the circle (`x^2 + y^2 <= (D/2)^2`), else 0, as hcipy's `make_circular_aperture`.
pub fn circular_aperture(grid: &Grid, diameter: f64) -> Vec<f64> {
    let r2 = 0.25 * diameter * diameter;
    grid.evaluate(|x, y| if x * x + y * y <= r2 { 1.0 } else { 0.0 })
}

/// The disk of `diameter` on `grid`, each pixel's transmission the fraction of its `s x s`
/// sub-pixel centres inside the disk (hcipy's `evaluate_supersampled(aperture, grid, s)`; `s = 1`
/// is [`circular_aperture`]).
pub fn supersampled_circular_aperture(grid: &Grid, diameter: f64, s: usize) -> Vec<f64> {
    let s = s.max(1);
    let r2 = 0.25 * diameter * diameter;
    let offsets: Vec<f64> = (0..s)
        .map(|k| ((k as f64 + 0.5) / s as f64 - 0.5) * grid.delta)
        .collect();
    grid.evaluate(|x, y| {
        let inside = offsets
            .iter()
            .flat_map(|dy| offsets.iter().map(move |dx| (x + dx, y + dy)))
            .filter(|(u, v)| u * u + v * v <= r2)
            .count();
        inside as f64 / (s * s) as f64
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Supersampling converges on the disk's area faster than the pixel centres do: on 60 pixels
    /// (the paper's pupil), six-fold supersampling is more than twice as near (measured 5.9e-5
    /// against 1.6e-4 of the area).
    #[test]
    fn supersampling_converges_on_the_disk_area() {
        let g = Grid::cell_centred(60, 1.0);
        let exact = std::f64::consts::PI / 4.0;
        let area = |a: Vec<f64>| a.iter().sum::<f64>() * g.weight();
        let hard = (area(circular_aperture(&g, 1.0)) - exact).abs();
        let fine = (area(supersampled_circular_aperture(&g, 1.0, 6)) - exact).abs();
        assert!(fine < hard / 2.0 && fine < 1e-4, "hard {hard:e}, supersampled {fine:e}");
        assert_eq!(supersampled_circular_aperture(&g, 1.0, 1), circular_aperture(&g, 1.0));
    }

    #[test]
    fn area_converges_to_disk_area() {
        let g = Grid::cell_centred(512, 1.0);
        let a: f64 = circular_aperture(&g, 1.0).iter().sum::<f64>() * g.weight();
        assert!((a - std::f64::consts::PI / 4.0).abs() < 2e-4, "{a}");
    }
}
