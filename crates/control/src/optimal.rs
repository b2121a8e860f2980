//! The optimal benchmark (new, not in the paper): every control period, the steady state that
//! minimises the global cost Σ c_i for the present demands, on the exact hydraulic model — every
//! on/off pattern of the pumps, from more than one start each. It is the floor against which the
//! other controllers are measured: no controller acting through the same actuators can do better
//! in steady state.
//!
//! For a pattern, the cost is a sum of squares, Σ r_i² with r = √λ_valve (Q_i − Q_demand,i) for
//! valves and √λ_pump (P − P_min)/P_max for running pumps, over the box n ∈ [n_min, n_max] (pumps
//! on), v ∈ [0, 1]; it is minimised by a projected Levenberg–Marquardt method with a
//! forward-difference Jacobian, each residual one steady solve (warm-started). Hand-written: the
//! problem is 7 variables and small, and a dense 7 × 7 solve per step is all it needs.
//!
//! Where a surrogate of the plant is at hand, its optimum for each pattern (smooth, so found by a
//! gradient method where the exact model has flat parts — a pump too slow to lift gives no
//! gradient at all) is one more start of the exact search; the result is still the exact model's.
//!
//! Each pattern is searched on its own copy of the model, warm-started from its own last
//! solution (not from whatever the pattern before it left), so the patterns are independent:
//! they could run in parallel, but on this project's two vCPUs that gained nothing (docs/mpc.md).
//!
//! With M action levels (`levels = M`, the MADRL agents' discrete action set, paper Eq. 8) the
//! benchmark is the best command on that grid instead: each pattern's continuous optimum rounded
//! to the nearest levels, then improved one agent at a time (each agent takes the level that lowers the
//! exact cost most, until no single change does) — a local optimum of the grid, the floor a
//! discrete policy is measured against.

use agents::{Action, AgentKind, Agents, pump_cost, valve_cost};
use hydraulics::{HydraulicState, LinkKind, Network, Solver};

use learning::env::actions::ActionLevels;

use crate::nlp::{Nlp, NlpSolver};
use crate::prediction::PlanObjective;
use crate::{ControlInput, ControlOutput, Controller};

/// The optimal benchmark controller.
pub struct Optimal {
    /// One search per pump on/off pattern (pattern k: pump b off where bit b of k is set), each
    /// with its own exact model warm-started from its own last solution.
    searches: Vec<Search>,
    /// The best command vector found last period (warm start).
    last: Vec<f64>,
    /// Evaluations of the last period.
    pub evaluations: usize,
    /// The discrete action set the optimum is restricted to, if any.
    levels: Option<ActionLevels>,
}

/// What the search of one pump pattern needs: the exact steady-state model with its solver and
/// warm start, and the surrogate guide.
struct Search {
    network: Network,
    agents: Agents,
    solver: Solver,
    state: HydraulicState,
    settings: Vec<f64>,
    links: Vec<usize>,
    kinds: Vec<AgentKind>,
    weights: Vec<f64>,
    power_min: Vec<f64>,
    power_max: Vec<f64>,
    bounds: Vec<(f64, f64)>,
    /// The pumps this search holds off.
    off: Vec<bool>,
    evaluations: usize,
    /// The surrogate's one-step objective (no rate limit), for starts.
    guide: Option<(PlanObjective, Nlp)>,
}

const MAX_ITERATIONS: usize = 40;
/// Surrogate optima, each corrected by the exact model's offset at the last (see
/// [`Optimal::guided_start`]).
const GUIDE_ITERATIONS: usize = 3;
/// Quasi-random start points per pump pattern, and local searches from the best of all starts.
const SAMPLES: usize = 16;
const LOCAL_SEARCHES: usize = 2;
const PRIMES: [usize; 8] = [2, 3, 5, 7, 11, 13, 17, 19];

/// The k-th element of the van der Corput sequence in `base`, in (0, 1).
fn halton(mut k: usize, base: usize) -> f64 {
    let (mut x, mut f) = (0.0, 1.0);
    while k > 0 {
        f /= base as f64;
        x += f * (k % base) as f64;
        k /= base;
    }
    x
}
const FD_STEP: f64 = 1e-5;

/// The box of each agent's command: its actuator range, with a running pump's speed above 0.
fn command_bounds(network: &Network, agents: &Agents) -> Vec<(f64, f64)> {
    learning::dataset::command_ranges(network, agents)
        .into_iter()
        .zip(&agents.list)
        .map(|((lo, hi), a)| if a.kind == AgentKind::Pump { (lo.max(1e-3), hi) } else { (lo, hi) })
        .collect()
}

/// The cheaper of two (commands, cost); on a tie the first, as a sequential search keeps it.
fn cheaper(a: (Vec<f64>, f64), b: (Vec<f64>, f64)) -> (Vec<f64>, f64) {
    if b.1 < a.1 { b } else { a }
}

impl Optimal {
    /// The benchmark; `surrogate`, if given, adds its optimum to the starts.
    pub fn new(network: &Network, agents: &Agents, surrogate: Option<learning::Surrogate>) -> Self {
        let kinds: Vec<AgentKind> = agents.list.iter().map(|a| a.kind).collect();
        let pumps: Vec<usize> = (0..kinds.len()).filter(|&i| kinds[i] == AgentKind::Pump).collect();
        let searches = (0..1usize << pumps.len())
            .map(|pattern| {
                let mut off = vec![false; kinds.len()];
                for (b, &i) in pumps.iter().enumerate() {
                    off[i] = pattern & (1 << b) != 0;
                }
                Search::new(network, agents, surrogate.clone(), off)
            })
            .collect();
        Optimal {
            searches,
            last: agents.list.iter().map(|a| if a.kind == AgentKind::Pump { 0.7 } else { 0.5 }).collect(),
            evaluations: 0,
            levels: None,
        }
    }

    /// The benchmark restricted to the discrete commands of `levels`.
    pub fn with_levels(mut self, levels: ActionLevels) -> Self {
        self.levels = Some(levels);
        self
    }

    /// The global cost of commands `u` (one per agent; a pump at 0 is off) for `demands`, from
    /// the exact steady state; infinite where the solver fails.
    pub fn global_cost(&mut self, u: &[f64], demands: &[f64]) -> f64 {
        self.searches[0].global_cost(u, demands)
    }
}

impl Search {
    fn new(network: &Network, agents: &Agents, surrogate: Option<learning::Surrogate>, off: Vec<bool>) -> Self {
        let mut solver = Solver::new(network);
        let settings = network.initial_settings();
        let mut state = HydraulicState::cold(network);
        let _ = solver.solve_steady(network, &settings, &mut state);
        Search {
            network: network.clone(),
            agents: agents.clone(),
            solver,
            state,
            settings,
            links: agents.list.iter().map(|a| a.link).collect(),
            kinds: agents.list.iter().map(|a| a.kind).collect(),
            weights: agents.list.iter().map(|a| a.weight).collect(),
            power_min: agents.list.iter().map(|a| a.power_min).collect(),
            power_max: agents.list.iter().map(|a| a.power_max).collect(),
            bounds: command_bounds(network, agents),
            off,
            evaluations: 0,
            guide: surrogate
                .map(|s| (PlanObjective::new(s, network, agents, 1), Nlp::new(NlpSolver::Panoc, agents.len(), 200))),
        }
    }

    /// The best command vector of this pattern for `demands`, and its cost. Starts: last
    /// period's optimum `last`, full speed with open valves, and a fixed set of quasi-random
    /// points (Halton); the local search runs from the best two of them and from the
    /// surrogate's optimum, since the landscape has flat parts (a pump too slow to lift gives no
    /// gradient at all).
    fn best(&mut self, last: &[f64], demands: &[f64]) -> Option<(Vec<f64>, f64)> {
        self.evaluations = 0;
        let n = self.kinds.len();
        let mut starts: Vec<Vec<f64>> = vec![last.to_vec(), self.bounds.iter().map(|b| b.1).collect()];
        for k in 1..=SAMPLES {
            starts.push(
                (0..n)
                    .map(|i| {
                        self.bounds[i].0 + halton(k, PRIMES[i % PRIMES.len()]) * (self.bounds[i].1 - self.bounds[i].0)
                    })
                    .collect(),
            );
        }
        let mut scored: Vec<(f64, Vec<f64>)> = starts
            .into_iter()
            .map(|mut u| {
                for (x, &off) in u.iter_mut().zip(&self.off) {
                    if off {
                        *x = 0.0;
                    }
                }
                (self.global_cost(&u, demands), u)
            })
            .collect();
        scored.sort_by(|a, b| a.0.total_cmp(&b.0));
        scored.truncate(LOCAL_SEARCHES);
        if let Some(u) = self.guided_start(demands) {
            scored.push((0.0, u));
        }
        scored.into_iter().map(|(_, start)| self.minimise(start, demands)).reduce(cheaper)
    }

    /// The best grid command near the continuous optimum `u`: the nearest levels, then
    /// single-agent level changes while any lowers the exact cost.
    fn snap(&mut self, levels: &ActionLevels, u: &[f64], demands: &[f64]) -> (Vec<f64>, f64) {
        let mut grid: Vec<f64> = u.iter().enumerate().map(|(i, &x)| levels.command(i, levels.nearest(i, x))).collect();
        let mut cost = self.global_cost(&grid, demands);
        loop {
            let mut improved = false;
            for i in 0..grid.len() {
                for a in 0..levels.levels() {
                    let mut trial = grid.clone();
                    trial[i] = levels.command(i, a);
                    if trial[i] == grid[i] {
                        continue;
                    }
                    // A gain beyond the solver's tolerance (the steady states are warm-started,
                    // so one command's cost varies in its last digits).
                    let c = self.global_cost(&trial, demands);
                    if c < cost - 1e-9 * (1.0 + cost) {
                        (grid, cost, improved) = (trial, c, true);
                    }
                }
            }
            if !improved {
                return (grid, cost);
            }
        }
    }

    /// The surrogate's optimum for the pattern `off` and `demands`, if there is a surrogate,
    /// corrected for the surrogate's error as offset-free MPC does: the offset d = y − g(u) of
    /// the exact steady state at the optimum is added to the model and the optimum sought again
    /// ([`GUIDE_ITERATIONS`] times).
    fn guided_start(&mut self, demands: &[f64]) -> Option<Vec<f64>> {
        let (objective, nlp) = self.guide.as_mut()?;
        let off = &self.off;
        let n = off.len();
        let on: Vec<bool> = off.iter().map(|o| !o).collect();
        // From mid-range commands with a full-range "rate limit": one step reaches anything.
        let mid: Vec<f64> = self.bounds.iter().map(|b| 0.5 * (b.0 + b.1)).collect();
        let (mut lower, mut upper) = (vec![0.0; n], vec![0.0; n]);
        objective.set_pattern(&on, &mid, 1.0, &mut lower, &mut upper);
        objective.demands.copy_from_slice(demands);
        objective.bias.fill(0.0);
        let mut x = vec![0.0; n];
        let mut y = vec![0.0; n];
        let mut state = self.state.clone();
        let mut u = mid;
        for _ in 0..GUIDE_ITERATIONS {
            nlp.minimise(&mut |x, g| objective.value(x, g), &mut x, &lower, &upper);
            u = objective.commands(&x, 0);
            let exact = learning::dataset::steady_outputs(
                &self.network,
                &self.agents,
                &mut self.solver,
                &mut self.settings,
                &mut state,
                &u,
                &mut y,
            );
            if exact.is_none() {
                break;
            }
            let predicted = objective.predict(&u);
            for i in 0..n {
                objective.bias[i] = if off[i] { 0.0 } else { y[i] - predicted[i] };
            }
        }
        Some(u)
    }

    /// The global cost of commands `u` (one per agent; a pump at 0 is off) for `demands`, from
    /// the exact steady state; infinite where the solver fails.
    fn global_cost(&mut self, u: &[f64], demands: &[f64]) -> f64 {
        let mut r = vec![0.0; u.len()];
        if self.residuals(u, demands, &mut r) { r.iter().map(|x| x * x).sum() } else { f64::INFINITY }
    }

    /// The residuals r (Σ r² = global cost); false if the steady state cannot be found.
    fn residuals(&mut self, u: &[f64], demands: &[f64], r: &mut [f64]) -> bool {
        self.evaluations += 1;
        for (&link, &x) in self.links.iter().zip(u) {
            self.settings[link] = x;
        }
        let mut trial = self.state.clone();
        if self.solver.solve_steady(&self.network, &self.settings, &mut trial).is_err() {
            return false;
        }
        for (i, &link) in self.links.iter().enumerate() {
            let q = trial.flows[link];
            r[i] = match (self.kinds[i], &self.network.links[link].kind) {
                (AgentKind::Pump, LinkKind::Pump(p)) => {
                    pump_cost(self.weights[i], p.pump_power(q, u[i]), self.power_min[i], self.power_max[i]).sqrt()
                }
                _ => valve_cost(self.weights[i], demands[i], q).sqrt() * (q - demands[i]).signum(),
            };
        }
        self.state = trial;
        true
    }

    /// Projected Levenberg–Marquardt from `u` with the pumps of this pattern held at 0.
    fn minimise(&mut self, mut u: Vec<f64>, demands: &[f64]) -> (Vec<f64>, f64) {
        let off = self.off.clone();
        let n = u.len();
        let free: Vec<usize> = (0..n).filter(|&i| !off[i]).collect();
        for i in 0..n {
            u[i] = if off[i] { 0.0 } else { u[i].clamp(self.bounds[i].0, self.bounds[i].1) };
        }
        let mut r = vec![0.0; n];
        if !self.residuals(&u, demands, &mut r) {
            return (u, f64::INFINITY);
        }
        let mut cost: f64 = r.iter().map(|x| x * x).sum();
        let mut mu = 1e-3;
        let m = free.len();
        let mut jac = vec![vec![0.0; n]; m]; // jac[k][i] = ∂r_i/∂u_free[k]
        let mut rp = vec![0.0; n];
        for _ in 0..MAX_ITERATIONS {
            for (k, &i) in free.iter().enumerate() {
                let (lo, hi) = self.bounds[i];
                let h = if u[i] + FD_STEP <= hi { FD_STEP } else { -FD_STEP };
                let mut up = u.clone();
                up[i] = (u[i] + h).clamp(lo, hi);
                if !self.residuals(&up, demands, &mut rp) {
                    return (u, cost);
                }
                for j in 0..n {
                    jac[k][j] = (rp[j] - r[j]) / h;
                }
            }
            // (JᵀJ + μ diag) δ = −Jᵀ r
            let mut a = vec![vec![0.0; m]; m];
            let mut g = vec![0.0; m];
            for p in 0..m {
                for q in 0..m {
                    a[p][q] = (0..n).map(|j| jac[p][j] * jac[q][j]).sum();
                }
                g[p] = -(0..n).map(|j| jac[p][j] * r[j]).sum::<f64>();
            }
            let mut improved = false;
            for _ in 0..8 {
                let mut damped = a.clone();
                for p in 0..m {
                    damped[p][p] += mu * (a[p][p] + 1e-9);
                }
                let Some(delta) = solve_dense(damped, g.clone()) else { break };
                let mut trial = u.clone();
                for (k, &i) in free.iter().enumerate() {
                    trial[i] = (u[i] + delta[k]).clamp(self.bounds[i].0, self.bounds[i].1);
                }
                let mut rt = vec![0.0; n];
                if self.residuals(&trial, demands, &mut rt) {
                    let c: f64 = rt.iter().map(|x| x * x).sum();
                    if c < cost {
                        let gain = cost - c;
                        u = trial;
                        r = rt;
                        cost = c;
                        mu = (mu / 3.0).max(1e-9);
                        improved = gain > 1e-12 * cost.max(1e-12);
                        break;
                    }
                }
                mu *= 4.0;
            }
            if !improved {
                break;
            }
        }
        (u, cost)
    }
}

/// Solve A x = b (small, dense, symmetric positive definite) by Gaussian elimination with
/// partial pivoting; `None` if singular.
fn solve_dense(mut a: Vec<Vec<f64>>, mut b: Vec<f64>) -> Option<Vec<f64>> {
    let n = b.len();
    for c in 0..n {
        let p = (c..n).max_by(|&i, &j| a[i][c].abs().total_cmp(&a[j][c].abs()))?;
        if a[p][c].abs() < 1e-300 {
            return None;
        }
        a.swap(c, p);
        b.swap(c, p);
        let (top, rest) = a.split_at_mut(c + 1);
        let pivot = &top[c];
        for (r, row) in rest.iter_mut().enumerate() {
            let f = row[c] / pivot[c];
            for (x, p) in row[c..].iter_mut().zip(&pivot[c..]) {
                *x -= f * p;
            }
            b[c + 1 + r] -= f * b[c];
        }
    }
    let mut x = vec![0.0; n];
    for c in (0..n).rev() {
        x[c] = (b[c] - (c + 1..n).map(|k| a[c][k] * x[k]).sum::<f64>()) / a[c][c];
    }
    Some(x)
}

impl Controller for Optimal {
    fn name(&self) -> &str {
        "optimal"
    }

    fn parameters(&self) -> Vec<(String, f64)> {
        vec![("levels".into(), self.levels.as_ref().map_or(0, ActionLevels::levels) as f64)]
    }

    fn control(&mut self, input: &ControlInput, _bus: &mut dyn agents::Transport) -> ControlOutput {
        let (last, levels) = (&self.last, &self.levels);
        // Each pattern's optimum, and on a grid the best grid point near each of them (a local
        // search on the grid, so more than one start).
        let found: Vec<(Vec<f64>, f64)> = self
            .searches
            .iter_mut()
            .filter_map(|search| {
                let (u, c) = search.best(last, input.demands)?;
                Some(match levels {
                    Some(levels) if c.is_finite() => search.snap(levels, &u, input.demands),
                    _ => (u, c),
                })
            })
            .collect();
        self.evaluations = self.searches.iter().map(|s| s.evaluations).sum();
        let bounds = &self.searches[0].bounds;
        let actions = match found.into_iter().reduce(cheaper) {
            Some((u, c)) if c.is_finite() => {
                self.last = u.iter().zip(bounds).map(|(&x, b)| if x == 0.0 { b.0 } else { x }).collect();
                u.into_iter().map(Action::Direct).collect()
            }
            _ => vec![Action::Hold; self.last.len()],
        };
        ControlOutput { actions }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn no_random_command_beats_the_optimum() {
        let (net, agents) = agents::booster_station();
        let mut opt = Optimal::new(&net, &agents, learning::Surrogate::shipped(&net.name));
        let mut rng: u64 = 7;
        let mut uniform = || {
            rng ^= rng << 13;
            rng ^= rng >> 7;
            rng ^= rng << 17;
            (rng >> 11) as f64 / (1u64 << 53) as f64
        };
        for case in 0..4 {
            let demands: Vec<f64> =
                agents.list.iter().map(|a| if a.kind == AgentKind::Valve { 0.8 * uniform() } else { 0.0 }).collect();
            let obs = vec![agents::Observation::default(); agents.len()];
            let out = opt
                .control(&ControlInput { time: 0.0, observations: &obs, demands: &demands }, &mut agents::NoTransport);
            let u: Vec<f64> =
                out.actions.iter().map(|a| if let Action::Direct(x) = a { *x } else { f64::NAN }).collect();
            let best = opt.global_cost(&u, &demands);
            assert!(best.is_finite());
            for _ in 0..300 {
                let v: Vec<f64> = agents
                    .list
                    .iter()
                    .map(|a| match a.kind {
                        AgentKind::Pump if uniform() < 0.2 => 0.0,
                        AgentKind::Pump => 0.4 + 0.6 * uniform(),
                        AgentKind::Valve => uniform(),
                    })
                    .collect();
                let c = opt.global_cost(&v, &demands);
                assert!(c >= best - 1e-9, "case {case}: random {v:?} costs {c} < optimum {best} at {u:?}");
            }
        }
    }

    #[test]
    fn the_grid_optimum_is_on_the_grid_and_no_single_level_change_beats_it() {
        let (net, agents) = agents::booster_station();
        let levels = ActionLevels::new(&net, &agents, 10).unwrap();
        let mut continuous = Optimal::new(&net, &agents, None);
        let mut grid = Optimal::new(&net, &agents, None).with_levels(levels.clone());
        let demands = [0.0, 0.0, 0.35, 0.6, 0.1, 0.45, 0.7];
        let demands: Vec<f64> =
            agents.list.iter().zip(demands).map(|(a, d)| if a.kind == AgentKind::Valve { d } else { 0.0 }).collect();
        let obs = vec![agents::Observation::default(); agents.len()];
        let input = ControlInput { time: 0.0, observations: &obs, demands: &demands };
        let commands = |out: ControlOutput| -> Vec<f64> {
            out.actions.iter().map(|a| if let Action::Direct(x) = a { *x } else { f64::NAN }).collect()
        };
        let u = commands(continuous.control(&input, &mut agents::NoTransport));
        let g = commands(grid.control(&input, &mut agents::NoTransport));
        let best = grid.global_cost(&g, &demands);
        for (i, &x) in g.iter().enumerate() {
            assert_eq!(x, levels.command(i, levels.nearest(i, x)), "agent {i}: {x} is not a level");
            for a in 0..levels.levels() {
                let mut v = g.clone();
                v[i] = levels.command(i, a);
                let c = grid.global_cost(&v, &demands);
                assert!(c >= best - 1e-8, "agent {i} level {a} ({c}) beats the grid optimum ({best})");
            }
        }
        let floor = continuous.global_cost(&u, &demands);
        assert!(best >= floor - 1e-12, "the grid ({best}) cannot beat the continuous optimum ({floor})");
        assert!(best > floor * 1.01, "ten levels cost something: {best} vs {floor}");
    }
}
