//! Latency of a real-time computation over many frames: its median, 95th percentile and worst
//! case, in microseconds. A loop at 800 Hz has 1250 us a frame; the median says whether the
//! computation keeps up on average, the 95th percentile and the maximum whether it keeps up on
//! its slow frames.

use serde::Serialize;

/// Order statistics of per-frame times, in microseconds.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Latency {
    pub median_us: f64,
    pub p95_us: f64,
    pub max_us: f64,
    /// Frames timed.
    pub frames: usize,
}

impl Latency {
    /// The statistics of `times_s` (seconds; the nearest-rank percentile); `None` for no frames.
    pub fn of_seconds(times_s: &[f64]) -> Option<Latency> {
        let mut us: Vec<f64> = times_s.iter().map(|t| t * 1e6).collect();
        if us.is_empty() {
            return None;
        }
        us.sort_by(f64::total_cmp);
        let at = |q: f64| us[((us.len() - 1) as f64 * q).round() as usize];
        Some(Latency {
            median_us: at(0.5),
            p95_us: at(0.95),
            max_us: us[us.len() - 1],
            frames: us.len(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn order_statistics_of_known_times() {
        // 1 .. 101 us: median 51, 95th percentile 96 (nearest rank of 0.95 x 100), max 101.
        let times: Vec<f64> = (1..=101).rev().map(|k| k as f64 * 1e-6).collect();
        let l = Latency::of_seconds(&times).unwrap();
        assert!((l.median_us - 51.0).abs() < 1e-9, "{l:?}");
        assert!((l.p95_us - 96.0).abs() < 1e-9, "{l:?}");
        assert!((l.max_us - 101.0).abs() < 1e-9, "{l:?}");
        assert_eq!(l.frames, 101);
        assert!(Latency::of_seconds(&[]).is_none());
    }
}
