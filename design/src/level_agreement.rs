//! Whether a cheap fidelity level can steer a search: the same designs scored at two levels, and
//! how alike the two rank them (Spearman's rank correlation of the Cramer-Rao bounds) and how far
//! their throughputs differ.

use crate::error::{DesignError, Result};

/// Ranks from 1 in ascending order, ties sharing the mean of the ranks they span.
pub fn ranks(values: &[f64]) -> Vec<f64> {
    let mut order: Vec<usize> = (0..values.len()).collect();
    order.sort_by(|&a, &b| values[a].total_cmp(&values[b]));
    let mut out = vec![0.0; values.len()];
    let mut start = 0;
    while start < order.len() {
        let mut end = start + 1;
        while end < order.len() && values[order[end]] == values[order[start]] {
            end += 1;
        }
        // Ranks start + 1 ..= end share their mean.
        let mean = 0.5 * (start + 1 + end) as f64;
        for &i in &order[start..end] {
            out[i] = mean;
        }
        start = end;
    }
    out
}

/// Spearman's rank correlation: Pearson's correlation of the ranks (ties averaged), in [-1, 1].
/// Infinite values rank at the ends (an unbounded Cramer-Rao bound is the worst); refuses fewer
/// than 3 pairs, NaN, and a side whose values are all equal.
pub fn spearman(a: &[f64], b: &[f64]) -> Result<f64> {
    let refuse = |message: String| DesignError::Parameter {
        name: "rank correlation".into(),
        value: a.len() as f64,
        expected: message,
    };
    if a.len() != b.len() || a.len() < 3 {
        return Err(refuse(format!(
            "at least 3 pairs, got {} and {} values",
            a.len(),
            b.len()
        )));
    }
    if a.iter().chain(b).any(|v| v.is_nan()) {
        return Err(refuse("values that are not NaN".into()));
    }
    let (ra, rb) = (ranks(a), ranks(b));
    let mean = 0.5 * (a.len() + 1) as f64;
    let (mut cov, mut va, mut vb) = (0.0, 0.0, 0.0);
    for (x, y) in ra.iter().zip(&rb) {
        cov += (x - mean) * (y - mean);
        va += (x - mean) * (x - mean);
        vb += (y - mean) * (y - mean);
    }
    if va == 0.0 || vb == 0.0 {
        return Err(refuse("values that are not all equal".into()));
    }
    Ok(cov / (va * vb).sqrt())
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// Without ties, rho = 1 - 6 sum d^2 / (n (n^2 - 1)) (Spearman's formula, independent of the
    /// Pearson form computed): one swap of neighbours among 5 gives 1 - 12 / 120 = 0.9.
    #[test]
    fn one_swap_of_five_is_0_9() {
        let rho = spearman(&[1.0, 2.0, 3.0, 4.0, 5.0], &[10.0, 30.0, 20.0, 40.0, 50.0]).unwrap();
        assert!((rho - 0.9).abs() < 1e-15, "{rho}");
    }

    #[test]
    fn ties_share_their_mean_rank() {
        assert_eq!(ranks(&[3.0, 1.0, 3.0, 2.0]), vec![3.5, 1.0, 3.5, 2.0]);
    }

    #[test]
    fn degenerate_inputs_are_refused() {
        assert!(spearman(&[1.0, 2.0], &[1.0, 2.0]).is_err());
        assert!(spearman(&[1.0, 2.0, 3.0], &[1.0, 2.0]).is_err());
        assert!(spearman(&[1.0, f64::NAN, 3.0], &[1.0, 2.0, 3.0]).is_err());
        let unbounded = spearman(&[1.0, f64::INFINITY, 3.0], &[1.0, 5.0, 3.0]).unwrap();
        assert!((unbounded - 1.0).abs() < 1e-15, "{unbounded}");
        assert!(spearman(&[1.0, 1.0, 1.0], &[1.0, 2.0, 3.0]).is_err());
    }

    proptest! {
        /// A strictly increasing map of one side leaves rho at 1, a decreasing one at -1; rho is
        /// symmetric and within [-1, 1].
        #[test]
        fn monotone_maps_and_bounds(a in prop::collection::vec(-1e3f64..1e3, 3..40),
                                    b in prop::collection::vec(-1e3f64..1e3, 40)) {
            let b = &b[..a.len()];
            if a.iter().any(|x| a.iter().filter(|y| *y == x).count() > 1) {
                return Ok(());
            }
            let up: Vec<f64> = a.iter().map(|x| 3.0 * x + x.tanh()).collect();
            let down: Vec<f64> = a.iter().map(|x| -x * x * x - x).collect();
            prop_assert!((spearman(&a, &up).unwrap() - 1.0).abs() < 1e-12);
            prop_assert!((spearman(&a, &down).unwrap() + 1.0).abs() < 1e-12);
            if let Ok(rho) = spearman(&a, b) {
                prop_assert!((-1.0 - 1e-12..=1.0 + 1e-12).contains(&rho));
                prop_assert!((rho - spearman(b, &a).unwrap()).abs() < 1e-12);
            }
        }
    }
}
