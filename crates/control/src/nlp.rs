//! Box-constrained nonlinear programming for (D)MPC: min f(x) s.t. lower ≤ x ≤ upper, with the
//! gradient given. Two maintained solvers behind one call, chosen by benchmark (docs/mpc.md):
//! PANOC from `optimization_engine` (projected quasi-Newton, built for embedded MPC) and SLSQP
//! from `slsqp` (the scipy algorithm the paper used).

use std::cell::RefCell;

use optimization_engine::{Problem, SolverError, constraints::Rectangle, panoc::PANOCCache, panoc::PANOCOptimizer};

/// Which solver.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NlpSolver {
    Panoc,
    Slsqp,
}

impl NlpSolver {
    /// From the controller parameter `solver`: 0 = PANOC, 1 = SLSQP.
    pub fn from_code(code: f64) -> Option<Self> {
        match code {
            0.0 => Some(NlpSolver::Panoc),
            1.0 => Some(NlpSolver::Slsqp),
            _ => None,
        }
    }
}

/// Tolerance on PANOC's fixed-point residual and SLSQP's relative cost change.
const TOLERANCE: f64 = 1e-6;
const LBFGS_MEMORY: usize = 8;

/// A solver with its cache for problems of one size.
pub struct Nlp {
    pub solver: NlpSolver,
    pub max_iterations: usize,
    cache: PANOCCache,
}

impl Nlp {
    pub fn new(solver: NlpSolver, size: usize, max_iterations: usize) -> Self {
        Nlp { solver, max_iterations, cache: PANOCCache::new(size.max(1), TOLERANCE, LBFGS_MEMORY) }
    }

    /// Minimise `f` from `x` (overwritten with the solution) over the box; `f(x, Some(g))` also
    /// writes ∇f into g. Returns f at the solution (∞ if the solver gave up without a point).
    pub fn minimise(
        &mut self,
        f: &mut dyn FnMut(&[f64], Option<&mut [f64]>) -> f64,
        x: &mut [f64],
        lower: &[f64],
        upper: &[f64],
    ) -> f64 {
        for ((x, lo), hi) in x.iter_mut().zip(lower).zip(upper) {
            *x = x.clamp(*lo, *hi);
        }
        // Both libraries take `Fn` callbacks; the objective keeps a workspace.
        let f = RefCell::new(f);
        match self.solver {
            NlpSolver::Panoc => {
                let bounds = Rectangle::new(Some(lower), Some(upper));
                let cost = |u: &[f64], c: &mut f64| -> Result<(), SolverError> {
                    *c = (f.borrow_mut())(u, None);
                    if c.is_finite() {
                        Ok(())
                    } else {
                        Err(SolverError::NotFiniteComputation("the MPC objective is not finite"))
                    }
                };
                let gradient = |u: &[f64], g: &mut [f64]| -> Result<(), SolverError> {
                    (f.borrow_mut())(u, Some(g));
                    Ok(())
                };
                self.cache.reset();
                let problem = Problem::new(&bounds, gradient, cost);
                let mut optimizer = PANOCOptimizer::new(problem, &mut self.cache).with_max_iter(self.max_iterations);
                // A run that stops at the iteration limit still leaves its best point in x.
                let _ = optimizer.solve(x);
            }
            NlpSolver::Slsqp => {
                let bounds: Vec<(f64, f64)> = lower.iter().zip(upper).map(|(&a, &b)| (a, b)).collect();
                let objective = |u: &[f64], g: Option<&mut [f64]>, _: &mut ()| (f.borrow_mut())(u, g);
                let tolerances = slsqp::StopTols { ftol_rel: TOLERANCE, ..slsqp::StopTols::default() };
                let no_constraints: [&dyn slsqp::Func<()>; 0] = [];
                let result =
                    slsqp::minimize(objective, x, &bounds, &no_constraints, (), self.max_iterations, Some(tolerances));
                let (Ok((_, best, _)) | Err((_, best, _))) = result;
                if best.len() == x.len() && best.iter().all(|v| v.is_finite()) {
                    x.copy_from_slice(&best);
                }
                for ((x, lo), hi) in x.iter_mut().zip(lower).zip(upper) {
                    *x = x.clamp(*lo, *hi);
                }
            }
        }
        let value = (f.borrow_mut())(x, None);
        if value.is_finite() { value } else { f64::INFINITY }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Rosenbrock in a box whose corner holds the constrained minimum.
    fn rosenbrock(x: &[f64], g: Option<&mut [f64]>) -> f64 {
        let (a, b) = (x[0], x[1]);
        if let Some(g) = g {
            g[0] = -2.0 * (1.0 - a) - 400.0 * a * (b - a * a);
            g[1] = 200.0 * (b - a * a);
        }
        (1.0 - a).powi(2) + 100.0 * (b - a * a).powi(2)
    }

    #[test]
    fn both_solvers_find_the_box_constrained_minimum() {
        for solver in [NlpSolver::Panoc, NlpSolver::Slsqp] {
            let mut nlp = Nlp::new(solver, 2, 500);
            // Unconstrained minimum (1, 1) inside the box.
            let mut x = [-1.0, 2.0];
            let v = nlp.minimise(&mut |x, g| rosenbrock(x, g), &mut x, &[-2.0, -2.0], &[2.0, 2.0]);
            assert!(v < 1e-6 && (x[0] - 1.0).abs() < 1e-2, "{solver:?}: {x:?} {v}");
            // Minimum on the bound a = 0.5: b = 0.25.
            let mut x = [0.0, 0.0];
            nlp.minimise(&mut |x, g| rosenbrock(x, g), &mut x, &[-2.0, -2.0], &[0.5, 2.0]);
            assert!((x[0] - 0.5).abs() < 1e-6 && (x[1] - 0.25).abs() < 1e-3, "{solver:?}: {x:?}");
        }
        assert_eq!(NlpSolver::from_code(1.0), Some(NlpSolver::Slsqp));
        assert_eq!(NlpSolver::from_code(2.0), None);
    }
}
