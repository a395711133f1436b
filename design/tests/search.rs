//! Each optimiser finds the known optimum of analytic objectives in the unit box.

use lantern_design::{Method, SearchSettings, minimise};

/// Rosenbrock's valley mapped from [-2, 2]^2 onto the unit box: minimum 0 at u = (0.75, 0.75).
fn rosenbrock(u: &[f64]) -> f64 {
    let (x, y) = (4.0 * u[0] - 2.0, 4.0 * u[1] - 2.0);
    (1.0 - x).powi(2) + 100.0 * (y - x * x).powi(2)
}

/// A tilted bowl whose minimum (0.2, 0.9, 0.5) is off the start.
fn bowl(u: &[f64]) -> f64 {
    (u[0] - 0.2).powi(2) + 3.0 * (u[1] - 0.9).powi(2) + 0.5 * (u[2] - 0.5).powi(2) + 0.4 * (u[0] - 0.2) * (u[2] - 0.5)
}

fn settings(method: Method, iterations: u64) -> SearchSettings {
    SearchSettings {
        method,
        iterations,
        seed: 7,
        step: 0.1,
        fd_step: 1e-6,
        particles: 24,
    }
}

#[test]
fn nelder_mead_finds_rosenbrocks_minimum() {
    let r = minimise(&rosenbrock, &[0.4, 0.6], &settings(Method::NelderMead, 400)).unwrap();
    assert!(
        (r.best[0] - 0.75).abs() < 1e-3 && (r.best[1] - 0.75).abs() < 1e-3,
        "{:?}",
        r.best
    );
    assert!(r.best_value < 1e-6);
}

#[test]
fn lbfgs_finds_the_bowls_minimum_on_finite_differences() {
    let r = minimise(&bowl, &[0.5, 0.5, 0.5], &settings(Method::Lbfgs, 100)).unwrap();
    for (b, t) in r.best.iter().zip([0.2, 0.9, 0.5]) {
        assert!((b - t).abs() < 1e-3, "{:?}", r.best);
    }
}

#[test]
fn particle_swarm_finds_the_bowls_minimum_and_is_reproducible() {
    let s = settings(Method::ParticleSwarm, 150);
    let r = minimise(&bowl, &[0.5, 0.5, 0.5], &s).unwrap();
    for (b, t) in r.best.iter().zip([0.2, 0.9, 0.5]) {
        assert!((b - t).abs() < 1e-2, "{:?}", r.best);
    }
    assert_eq!(r, minimise(&bowl, &[0.5, 0.5, 0.5], &s).unwrap());
}

#[test]
fn a_minimum_outside_the_box_is_found_on_its_face() {
    // The bowl's minimum moved to u0 = -0.3: the constrained optimum is on the face u0 = 0.
    let outside = |u: &[f64]| (u[0] + 0.3).powi(2) + (u[1] - 0.4).powi(2);
    for method in [Method::NelderMead, Method::ParticleSwarm] {
        let r = minimise(&outside, &[0.5, 0.5], &settings(method, 200)).unwrap();
        assert!(
            r.best[0].abs() < 1e-2 && (r.best[1] - 0.4).abs() < 1e-2,
            "{method:?}: {:?}",
            r.best
        );
    }
}

#[test]
fn bad_searches_are_refused() {
    assert!(minimise(&bowl, &[], &settings(Method::NelderMead, 10)).is_err());
    assert!(minimise(&bowl, &[1.5, 0.5, 0.5], &settings(Method::NelderMead, 10)).is_err());
    let mut s = settings(Method::NelderMead, 10);
    s.step = 0.0;
    assert!(minimise(&bowl, &[0.5, 0.5, 0.5], &s).is_err());
    s = settings(Method::ParticleSwarm, 10);
    s.particles = 1;
    assert!(minimise(&bowl, &[0.5, 0.5, 0.5], &s).is_err());
}
