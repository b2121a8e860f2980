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

/// An objective f(x) that, given `Some(g)`, also writes ∇f(x) into g.
pub type Objective<'a> = dyn FnMut(&[f64], Option<&mut [f64]>) -> f64 + 'a;

/// A cost as the searches compare it: one that is not finite (NaN, ±∞: the objective could not
/// be evaluated there) counts as +∞, so that it never wins a comparison `<` and any finite cost
/// beats it. A NaN compared as it is would never lose one either: `c < NaN` is false for every c.
pub fn cost_or_infinity(cost: f64) -> f64 {
    if cost.is_finite() { cost } else { f64::INFINITY }
}

/// A solver with its cache for problems of one size.
pub struct Nlp {
    pub solver: NlpSolver,
    pub max_iterations: usize,
    cache: PANOCCache,
    /// Solver iterations and runs since the counters were last read (PANOC only).
    pub iterations: usize,
    pub runs: usize,
}

impl Nlp {
    pub fn new(solver: NlpSolver, size: usize, max_iterations: usize) -> Self {
        Nlp {
            solver,
            max_iterations,
            cache: PANOCCache::new(size.max(1), TOLERANCE, LBFGS_MEMORY),
            iterations: 0,
            runs: 0,
        }
    }

    /// Minimise `f` from `x` (overwritten with the solution) over the box; `f(x, Some(g))` also
    /// writes ∇f into g. Returns f at the solution, which is then finite with x finite in the
    /// box. Where the solver leaves no point of finite cost (the objective or its gradient NaN
    /// or infinite on its way), x is the start, moved into the box (an entry that is not finite
    /// at the lower bound), and the value f there, or ∞ if that is not finite either — never
    /// NaN. Bounds that are not finite or with lower > upper: ∞, x untouched.
    pub fn minimise(&mut self, f: &mut Objective, x: &mut [f64], lower: &[f64], upper: &[f64]) -> f64 {
        if !lower.iter().zip(upper).all(|(lo, hi)| lo.is_finite() && hi.is_finite() && lo <= hi) {
            return f64::INFINITY;
        }
        for ((x, lo), hi) in x.iter_mut().zip(lower).zip(upper) {
            *x = if x.is_finite() { x.clamp(*lo, *hi) } else { *lo };
        }
        let start = x.to_vec();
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
                    if g.iter().all(|v| v.is_finite()) {
                        Ok(())
                    } else {
                        Err(SolverError::NotFiniteComputation("the MPC objective's gradient is not finite"))
                    }
                };
                self.cache.reset();
                let problem = Problem::new(&bounds, gradient, cost);
                let mut optimizer = PANOCOptimizer::new(problem, &mut self.cache).with_max_iter(self.max_iterations);
                // A run that stops at the iteration limit still leaves its best point in x.
                if let Ok(status) = optimizer.solve(x) {
                    self.iterations += status.iterations();
                }
                self.runs += 1;
            }
            NlpSolver::Slsqp => {
                let bounds: Vec<(f64, f64)> = lower.iter().zip(upper).map(|(&a, &b)| (a, b)).collect();
                let objective = |u: &[f64], g: Option<&mut [f64]>, _: &mut ()| (f.borrow_mut())(u, g);
                let tolerances = slsqp::StopTols { ftol_rel: TOLERANCE, ..slsqp::StopTols::default() };
                let no_constraints: [&dyn slsqp::Func<()>; 0] = [];
                let result =
                    slsqp::minimize(objective, x, &bounds, &no_constraints, (), self.max_iterations, Some(tolerances));
                let (Ok((_, best, _)) | Err((_, best, _))) = result;
                self.runs += 1;
                if best.len() == x.len() && best.iter().all(|v| v.is_finite()) {
                    x.copy_from_slice(&best);
                }
                for ((x, lo), hi) in x.iter_mut().zip(lower).zip(upper) {
                    *x = x.clamp(*lo, *hi);
                }
            }
        }
        let f = f.into_inner();
        if x.iter().all(|v| v.is_finite()) {
            let value = f(x, None);
            if value.is_finite() {
                return value;
            }
        }
        x.copy_from_slice(&start);
        cost_or_infinity(f(x, None))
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

    /// Rosenbrock, NaN (value and gradient) beyond a = 0.5: the minimum (1, 1) lies in the NaN.
    fn rosenbrock_nan_beyond_half(x: &[f64], g: Option<&mut [f64]>) -> f64 {
        if x[0] > 0.5 {
            if let Some(g) = g {
                g.fill(f64::NAN);
            }
            return f64::NAN;
        }
        rosenbrock(x, g)
    }

    #[test]
    fn a_nan_objective_is_never_the_result() {
        for solver in [NlpSolver::Panoc, NlpSolver::Slsqp] {
            let mut nlp = Nlp::new(solver, 2, 500);
            for start in [[-1.0, 2.0], [0.4, 0.1], [f64::NAN, 0.0]] {
                let mut x = start;
                let v = nlp.minimise(&mut |x, g| rosenbrock_nan_beyond_half(x, g), &mut x, &[-2.0, -2.0], &[2.0, 2.0]);
                assert!(v.is_finite() && x.iter().all(|x| x.is_finite()), "{solver:?} from {start:?}: {x:?} {v}");
                assert_eq!(v, rosenbrock_nan_beyond_half(&x, None), "{solver:?}: the value is f at x");
                // no better than the finite part's best, f(0.5, 0.25) = 0.25, and not worse than the start
                let from = rosenbrock(&[if start[0].is_nan() { -2.0 } else { start[0] }, start[1]], None);
                assert!(v >= 0.25 - 1e-9 && v <= from, "{solver:?} from {start:?}: {v}");
            }
            // NaN everywhere: no point has a cost; x is the start in the box
            let mut x = [3.0, f64::NAN];
            let v = nlp.minimise(&mut |_, _| f64::NAN, &mut x, &[-2.0, -2.0], &[2.0, 2.0]);
            assert_eq!((v, x), (f64::INFINITY, [2.0, -2.0]), "{solver:?}");
            // a finite objective with a NaN gradient: the start, at its cost
            let mut x = [0.3, 0.3];
            let v = nlp.minimise(
                &mut |x, g| {
                    if let Some(g) = g {
                        g.fill(f64::NAN);
                    }
                    rosenbrock(x, None)
                },
                &mut x,
                &[-2.0, -2.0],
                &[2.0, 2.0],
            );
            assert!(v.is_finite() && v == rosenbrock(&x, None), "{solver:?}: {x:?} {v}");
            // an objective that fails during the solve (NaN from its fifth evaluation on): no
            // point has a finite cost any more, and x is the start
            let mut calls = 0;
            let mut x = [-1.0, 2.0];
            let v = nlp.minimise(
                &mut |x, g| {
                    calls += 1;
                    if calls < 5 { rosenbrock(x, g) } else { f64::NAN }
                },
                &mut x,
                &[-2.0, -2.0],
                &[2.0, 2.0],
            );
            assert_eq!((v, x), (f64::INFINITY, [-1.0, 2.0]), "{solver:?}");
            // bounds that are no box
            let mut x = [0.0, 0.0];
            let v = nlp.minimise(&mut |x, g| rosenbrock(x, g), &mut x, &[0.0, f64::NAN], &[1.0, 1.0]);
            assert_eq!((v, x), (f64::INFINITY, [0.0, 0.0]));
        }
        assert_eq!(cost_or_infinity(f64::NAN), f64::INFINITY);
        assert_eq!(cost_or_infinity(f64::NEG_INFINITY), f64::INFINITY);
        assert_eq!(cost_or_infinity(2.5), 2.5);
    }
}
