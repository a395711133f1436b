//! The `cone` solver: the paper's cross-term least squares with every `(cos Delta, sin Delta)`
//! pair constrained to the unit disk (a second-order cone `||(c, s)|| <= 1`) and a Tikhonov term
//! `lambda ||d||^2`, a convex quadratic cone program solved per port by clarabel:
//! minimise `1/2 d^T P d + q^T d`, `P = 2 (D^T D + lambda I)`, `q = -2 D^T c`,
//! subject to `(1, c_n, s_n) in SOC(3)` for every pair `n`.

use clarabel::algebra::CscMatrix;
use clarabel::solver::{DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT};
use lantern_model::C64;
use rayon::prelude::*;

use super::cross_terms::CrossTermSystem;
use crate::error::{CalibError, Result};

/// Tikhonov weight relative to the mean diagonal of `D^T D`.
const TIKHONOV_RELATIVE: f64 = 1e-4;

/// Rows of `A` by the cone-constrained least squares, one clarabel solve a port.
pub(crate) fn solve_rows(system: &CrossTermSystem) -> Result<Vec<Vec<C64>>> {
    (0..system.ports())
        .into_par_iter()
        .map(|p| {
            let cos_sin = solve_port(system, p)?;
            Ok(system.row(p, &cos_sin))
        })
        .collect()
}

fn solve_port(system: &CrossTermSystem, p: usize) -> Result<Vec<f64>> {
    let (normal, rhs) = system.normal_equations(p);
    let dim = normal.nrows();
    // Scaling the objective by the mean diagonal keeps the interior-point iterations well posed.
    let mean_diagonal = (0..dim).map(|a| normal[(a, a)]).sum::<f64>() / dim as f64;
    let scale = if mean_diagonal > 0.0 { 1.0 / mean_diagonal } else { 1.0 };
    let lambda = TIKHONOV_RELATIVE;
    let (mut rows, mut cols, mut values) = (Vec::new(), Vec::new(), Vec::new());
    for b in 0..dim {
        for a in 0..=b {
            let v = 2.0 * scale * normal[(a, b)] + if a == b { 2.0 * lambda } else { 0.0 };
            if v != 0.0 {
                rows.push(a);
                cols.push(b);
                values.push(v);
            }
        }
    }
    let objective = CscMatrix::new_from_triplets(dim, dim, rows, cols, values);
    let linear: Vec<f64> = (0..dim).map(|a| -2.0 * scale * rhs[a]).collect();
    let pairs = dim / 2;
    let (mut rows, mut cols, mut values) = (Vec::new(), Vec::new(), Vec::new());
    let mut bound = vec![0.0; 3 * pairs];
    for n in 0..pairs {
        bound[3 * n] = 1.0;
        for (offset, column) in [(1, 2 * n), (2, 2 * n + 1)] {
            rows.push(3 * n + offset);
            cols.push(column);
            values.push(-1.0);
        }
    }
    let constraints = CscMatrix::new_from_triplets(3 * pairs, dim, rows, cols, values);
    let cones = vec![SupportedConeT::SecondOrderConeT(3); pairs];
    let settings = DefaultSettingsBuilder::default()
        .verbose(false)
        .build()
        .map_err(|e| CalibError::Solver(format!("clarabel settings: {e:?}")))?;
    let mut solver = DefaultSolver::new(&objective, &linear, &constraints, &bound, &cones, settings)
        .map_err(|e| CalibError::Solver(format!("clarabel set-up for port {p}: {e:?}")))?;
    solver.solve();
    match solver.solution.status {
        SolverStatus::Solved | SolverStatus::AlmostSolved => Ok(solver.solution.x.clone()),
        status => Err(CalibError::Solver(format!("clarabel on port {p}: {status:?}"))),
    }
}
