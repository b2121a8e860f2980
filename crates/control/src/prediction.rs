//! The (D)MPC prediction and objective on the learned surrogate (paper §2.3.1).
//!
//! A plan covers the horizon of L control steps: commands u(0) … u(L−1), written as increments
//! Δu(j) = u(j) − u(j−1) from the commands u(−1) in force, each in [−δ, δ] — the rate limit, as a
//! box, so that a projection method applies. The steady-state surrogate predicts each step,
//! ŷ(j) = g(u(j)) + d, with d the measured offset of the model (offset-free MPC: d is filtered
//! from y_measured − g(u_actual)); the objective is
//!
//! V = Σ_j Σ_i ρ_i c_i(ŷ_i(j)) + κ Σ_j Σ_i dist(u_i(j), [lo_i, hi_i])²
//!     + κ_s Σ_j Σ_sets Σ_{i running in the set} (u_i(j) − ū_set(j))²,
//!
//! with c_i the pump and valve costs (paper Eq. 3, 4; ρ_i = 1) and the exterior penalty κ keeping
//! the sum of increments within the actuator range [lo_i, hi_i] (the surrogate is evaluated at
//! the range's nearest point). A stopped pump (u = 0) draws exactly P_min: cost 0, no gradient;
//! a stopped member of a parallel set has no range penalty either ([`PlanObjective::is_fixed`]).
//!
//! The last term draws the running members of a parallel set ([`pump_sets`]: identical pumps
//! between the same two nodes) towards their mean speed ū_set (κ_s = [`SET_SPEED_PENALTY`]).
//! Such pumps work against one head: a member slower than its twin delivers less, down to zero
//! flow at its shut-off head — power spent for nothing — and equal speeds are the only ones at
//! which they can share the flow equally (the cheapest split where a pump's power is convex in
//! its flow at that head; the pump cost is convex in the power besides). The surrogate, which
//! cannot tell identical pumps apart beyond its error, would otherwise let that error set their
//! speeds. Equal speed does not make them share on the rising part of a head curve (α2 > 0):
//! there one member at zero flow and its twin at Q = −α2 n / α1 reach the same (shut-off) head,
//! and the steady solve can settle there; docs/families.md gives what that costs.

use agents::{AgentKind, Agents, pump_cost, valve_cost};
use hydraulics::Network;
use learning::{Surrogate, SurrogateWorkspace};

mod held;

pub use held::HeldOthers;

/// κ of the range penalty (cost units per unit of command squared).
const RANGE_PENALTY: f64 = 1e3;

/// κ_s of the parallel sets' equal-speed penalty (cost units per unit of speed squared): a
/// member 0.1 off its set's mean costs 0.01 a step, of the order of a running pump's cost c_i.
/// A stiff tie (κ_s = κ = 10³) costs more on the building of two pumps in parallel per zone
/// (docs/families.md): a second member can then start only near its twin's speed.
pub const SET_SPEED_PENALTY: f64 = 1.0;

/// The plan objective V(Δu) and its gradient.
pub struct PlanObjective {
    surrogate: Surrogate,
    /// One workspace per step of the horizon, so that each keeps its step's activations for the
    /// gradient that follows a cost at the same plan; and one for [`PlanObjective::predict`].
    stages: Vec<SurrogateWorkspace>,
    ws: SurrogateWorkspace,
    pub horizon: usize,
    kinds: Vec<AgentKind>,
    /// The actuator range of each agent: (n_min, n_max) for a pump, (0, 1) for a valve.
    ranges: Vec<(f64, f64)>,
    weights: Vec<f64>,
    power_min: Vec<f64>,
    power_max: Vec<f64>,
    /// The parallel sets of two or more pumps (agent indices, [`pump_sets`]).
    sets: Vec<Vec<usize>>,
    /// Per agent: whether it has no range penalty while stopped ([`PlanObjective::is_fixed`]):
    /// the members of a parallel set; MPC with its release rule on sets it for every pump.
    pub unpenalised_when_stopped: Vec<bool>,
    /// Commands in force, u(−1), one per agent.
    pub start: Vec<f64>,
    /// The range of each agent's command for the pattern being optimised: a running pump
    /// [n_min, n_max], a stopped one [0, 0], a valve [0, 1].
    pub lower: Vec<f64>,
    pub upper: Vec<f64>,
    /// Per agent: out of reach of the central unit (its messages stopped arriving,
    /// [`crate::central`]): its commands fixed at the start over the whole horizon (it holds
    /// its last command), no cost counted for it (its demand is unknown), its outputs still
    /// predicted by the surrogate at that command.
    pub lost: Vec<bool>,
    /// Valve demands (m³/h; 0 for pumps).
    pub demands: Vec<f64>,
    /// Model offset d per agent (W for pumps, m³/h for valves).
    pub bias: Vec<f64>,
    cumulative: Vec<f64>,
    clamped: Vec<f64>,
    dy: Vec<f64>,
    du: Vec<f64>,
    gu: Vec<f64>,
    /// Evaluations of V since the counter was last reset (diagnostics).
    pub evaluations: usize,
    /// The others' plans held for [`PlanObjective::value_along`].
    held: Option<HeldOthers>,
    /// The agents whose costs and range penalties V counts, ascending: those whose outputs the
    /// surrogate predicts (every agent, or a neighbourhood: [`Surrogate::with_outputs`]).
    counted: Vec<usize>,
    /// Per agent: whether it is among `counted`.
    is_counted: Vec<bool>,
}

impl PlanObjective {
    /// V on `surrogate` over `horizon` steps, counting the agents whose outputs it predicts
    /// (every agent's, or those of a surrogate [`Surrogate::with_outputs`] a neighbourhood N,
    /// listed ascending): then
    ///
    /// V_N = Σ_j Σ_{i ∈ N} ρ_i c_i(ŷ_i(j)) + κ Σ_j Σ_{i ∈ N} dist(u_i(j), [lo_i, hi_i])²
    ///     + κ_s Σ_j Σ_{sets with a member in N} Σ_{i running} (u_i(j) − ū_set(j))²,
    ///
    /// every agent's command still an input: a DMPC agent's objective over its neighbourhood
    /// (docs/mpc.md, "Neighbourhood DMPC").
    pub fn new(surrogate: Surrogate, network: &Network, agents: &Agents, horizon: usize) -> Self {
        let n = agents.len();
        let counted: Vec<usize> = surrogate.output_agents().into_iter().filter(|&i| i < n).collect();
        let ws = surrogate.workspace();
        let mut objective = PlanObjective {
            stages: (0..horizon).map(|_| surrogate.workspace()).collect(),
            surrogate,
            ws,
            horizon,
            kinds: agents.list.iter().map(|a| a.kind).collect(),
            ranges: learning::dataset::command_ranges(network, agents),
            weights: agents.list.iter().map(|a| a.weight).collect(),
            power_min: agents.list.iter().map(|a| a.power_min).collect(),
            power_max: agents.list.iter().map(|a| a.power_max).collect(),
            sets: pump_sets(network, agents).into_iter().filter(|set| set.len() > 1).collect(),
            unpenalised_when_stopped: Vec::new(),
            start: vec![0.0; n],
            lower: vec![0.0; n],
            upper: vec![1.0; n],
            lost: vec![false; n],
            demands: vec![0.0; n],
            bias: vec![0.0; n],
            cumulative: vec![0.0; n],
            clamped: vec![0.0; n],
            du: vec![0.0; n],
            gu: vec![0.0; n * horizon],
            evaluations: 0,
            held: None,
            is_counted: (0..n).map(|i| counted.contains(&i)).collect(),
            dy: vec![0.0; counted.len()],
            counted,
        };
        let counted = &objective.counted;
        objective.sets.retain(|set| set.iter().any(|p| counted.contains(p)));
        objective.unpenalised_when_stopped = vec![false; n];
        for &i in objective.sets.iter().flatten() {
            objective.unpenalised_when_stopped[i] = true;
        }
        objective
    }

    /// The agents whose costs V counts, ascending: those whose outputs the surrogate predicts.
    pub fn counted(&self) -> &[usize] {
        &self.counted
    }

    pub fn agents(&self) -> usize {
        self.kinds.len()
    }

    pub fn kind(&self, i: usize) -> AgentKind {
        self.kinds[i]
    }

    /// n_min of agent i if it is a pump (0 for a valve).
    pub fn speed_min(&self, i: usize) -> f64 {
        if self.kinds[i] == AgentKind::Pump { self.ranges[i].0 } else { 0.0 }
    }

    /// The parallel sets of two or more pumps, upstream first ([`pump_sets`]).
    pub fn sets(&self) -> &[Vec<usize>] {
        &self.sets
    }

    /// Staging of a parallel set, as booster sets are run (a cascade): another member may start
    /// only where every member running now, `running`, runs at n_max − δ or faster after the
    /// commands `command` (true where none runs). Identical pumps on the rising part of their
    /// head curve do not share the flow — at equal speed one carries it and its twin stands at
    /// shut-off, drawing power for nothing (docs/families.md) — so a second member pays only
    /// where the first cannot go faster; the surrogate, which predicts a smooth split, is not
    /// asked. One member more per control step: a member started this step is not yet at n_max.
    pub fn may_start_another(&self, running: impl IntoIterator<Item = usize>, command: &[f64], delta: f64) -> bool {
        running.into_iter().all(|p| command[p] >= self.ranges[p].1 - delta)
    }

    /// Whether the pump pattern `on` keeps every parallel set's staging
    /// ([`PlanObjective::may_start_another`]) from the commands in force `command` (a pump runs
    /// where its command is above 0): no set runs more members than now, or one more where that
    /// may start.
    pub fn keeps_staging(&self, on: &[bool], command: &[f64], delta: f64) -> bool {
        self.sets.iter().all(|set| {
            let running = || set.iter().copied().filter(|&p| command[p] > 0.0);
            let (now, next) = (running().count(), set.iter().filter(|&&p| on[p]).count());
            next <= now || (next == now + 1 && self.may_start_another(running(), command, delta))
        })
    }

    /// κ_s Σ_sets Σ_{running i} (u_i − ū_set)² for commands `u` (a pump runs where u_i > 0), its
    /// gradient added to `grad`: 2 κ_s (u_i − ū_set) (the deviations from a mean sum to zero).
    fn set_speed_penalty(&self, u: &[f64], mut grad: Option<&mut [f64]>) -> f64 {
        let mut total = 0.0;
        for set in &self.sets {
            add_set_speed_penalty(set, u, grad.as_deref_mut(), &mut total);
        }
        total
    }

    /// Set up the plan for a pump on/off pattern (`on[i]`, ignored for valves) from the commands
    /// in force, with the rate limit δ per step, and write the bounds of the increments into
    /// `x_lower`, `x_upper` (L × n). A pump switched on starts from n_min (so u(0) ≤ n_min + δ);
    /// switching a pump on or off is a discrete event that the rate limit does not restrict.
    /// A `lost` agent's increments are fixed at 0: it holds the command in force.
    pub fn set_pattern(&mut self, on: &[bool], command: &[f64], delta: f64, x_lower: &mut [f64], x_upper: &mut [f64]) {
        let n = self.kinds.len();
        for i in 0..n {
            let (lo, hi) = self.ranges[i];
            let (start, lower, upper, step) = match self.kinds[i] {
                AgentKind::Pump if !on[i] => (0.0, 0.0, 0.0, 0.0),
                AgentKind::Pump => (if command[i] > 0.0 { command[i].clamp(lo, hi) } else { lo }, lo, hi, delta),
                AgentKind::Valve => (command[i].clamp(lo, hi), lo, hi, delta),
            };
            let step = if self.lost[i] { 0.0 } else { step };
            self.start[i] = start;
            self.lower[i] = lower;
            self.upper[i] = upper;
            for j in 0..self.horizon {
                x_lower[j * n + i] = -step;
                x_upper[j * n + i] = step;
            }
        }
    }

    /// Whether agent i is a stopped pump (range [0, 0] for the pattern being optimised) marked
    /// `unpenalised_when_stopped`. Its increments are fixed at 0 by their box [0, 0], so it needs
    /// no range penalty: the penalty could act only where a solver probes outside the box —
    /// PANOC does, for its Lipschitz estimate at the start (a step of 10⁻¹² in every entry) — and
    /// its curvature there, 2κ over the horizon, made that estimate about 10⁴ and PANOC's step
    /// γ = 0.95 / L so small that its plans stalled at "hold" (docs/mpc.md). Not for the booster
    /// station's pumps in series: there it moved MPC's day cost 56.25 → 56.38.
    /// A `lost` agent, held at its command in force, is fixed the same way.
    fn is_fixed(&self, i: usize) -> bool {
        self.lost[i] || (self.lower[i] == self.upper[i] && self.unpenalised_when_stopped[i])
    }

    /// The surrogate's outputs for commands `u`, without the offset: those of the counted
    /// agents, in their order ([`PlanObjective::counted`]).
    pub fn predict(&mut self, u: &[f64]) -> Vec<f64> {
        self.surrogate.predict(u, &mut self.ws).to_vec()
    }

    /// The surrogate's output of agent i for commands `u`, without the offset (NaN where it is
    /// not counted).
    pub fn predict_agent(&mut self, u: &[f64], i: usize) -> f64 {
        let y = self.surrogate.predict(u, &mut self.ws);
        self.surrogate.output_of_agent(i).map_or(f64::NAN, |k| y[k])
    }

    /// Σ_i ρ_i c_i(g(u) + d) for commands `u` at step `j` of the horizon; with `grad`, also its
    /// gradient w.r.t. u.
    fn stage_cost(&mut self, j: usize, u: &[f64], grad: Option<&mut [f64]>) -> f64 {
        let (mut stage, mut dy) = (std::mem::take(&mut self.stages[j]), std::mem::take(&mut self.dy));
        let y = self.surrogate.predict(u, &mut stage);
        let cost = self.output_costs(u, y, &mut dy);
        if let Some(g) = grad {
            self.surrogate.input_gradient(&mut stage, &dy, g);
        }
        (self.stages[j], self.dy) = (stage, dy);
        cost
    }

    /// Σ_{counted i} ρ_i c_i(ŷ_i + d_i) for the outputs `y` (in the order of
    /// [`PlanObjective::counted`]) at commands `u`, and ∂/∂ŷ_i into `dy` (the same order): a
    /// running pump's cost of its power, a valve's of its flow against its demand; nothing for a
    /// stopped pump or a `lost` agent.
    fn output_costs(&self, u: &[f64], y: &[f64], dy: &mut [f64]) -> f64 {
        let mut cost = 0.0;
        for (k, &i) in self.counted.iter().enumerate() {
            let (c, slope) = match self.kinds[i] {
                _ if self.lost[i] => (0.0, 0.0),
                AgentKind::Pump if u[i] <= 0.0 => (0.0, 0.0),
                AgentKind::Pump => {
                    let p = y[k] + self.bias[i];
                    let w = self.weights[i];
                    let slope = 2.0 * w * (p - self.power_min[i]) / (self.power_max[i] * self.power_max[i]);
                    (pump_cost(w, p, self.power_min[i], self.power_max[i]), slope)
                }
                AgentKind::Valve => {
                    let q = y[k] + self.bias[i];
                    let w = self.weights[i];
                    (valve_cost(w, self.demands[i], q), -2.0 * w * (self.demands[i] - q))
                }
            };
            cost += c;
            dy[k] = slope;
        }
        cost
    }

    /// κ (u_i − clamp(u_i))² of agent i's cumulative command `cumulative` clamped to `clamped`
    /// (none for a fixed agent, [`PlanObjective::is_fixed`], or one not counted): (the penalty,
    /// u_i − clamp(u_i)).
    fn range_penalty(&self, i: usize, cumulative: f64, clamped: f64) -> (f64, f64) {
        let outside = if self.is_fixed(i) || !self.is_counted[i] { 0.0 } else { cumulative - clamped };
        (RANGE_PENALTY * outside * outside, outside)
    }

    /// V for the increments `x` (step-major: x[j·n + i] = Δu_i(j)); with `grad`, ∇V.
    pub fn value(&mut self, x: &[f64], grad: Option<&mut [f64]>) -> f64 {
        self.evaluations += 1;
        let n = self.kinds.len();
        self.cumulative.copy_from_slice(&self.start);
        let mut total = 0.0;
        for j in 0..self.horizon {
            for i in 0..n {
                self.cumulative[i] += x[j * n + i];
                self.clamped[i] = self.cumulative[i].clamp(self.lower[i], self.upper[i]);
            }
            let clamped = std::mem::take(&mut self.clamped);
            let mut du = std::mem::take(&mut self.du);
            total += self.stage_cost(j, &clamped, grad.is_some().then_some(&mut du[..]));
            total += self.set_speed_penalty(&clamped, grad.is_some().then_some(&mut du[..]));
            for i in 0..n {
                let (penalty, outside) = self.range_penalty(i, self.cumulative[i], clamped[i]);
                total += penalty;
                if grad.is_some() {
                    self.gu[j * n + i] = if outside == 0.0 { du[i] } else { 2.0 * RANGE_PENALTY * outside };
                }
            }
            self.clamped = clamped;
            self.du = du;
        }
        if let Some(g) = grad {
            // ∂V/∂Δu(k) = Σ_{j ≥ k} ∂V/∂u(j): suffix sums over the horizon.
            for i in 0..n {
                let mut acc = 0.0;
                for j in (0..self.horizon).rev() {
                    acc += self.gu[j * n + i];
                    g[j * n + i] = acc;
                }
            }
        }
        total
    }

    /// The commands of step `j` of a plan: u(j) = clamp(u(j−1) + Δu(j)), from the start, so each
    /// step moves at most δ and stays in the range.
    pub fn commands(&self, x: &[f64], j: usize) -> Vec<f64> {
        let n = self.kinds.len();
        let mut u = self.start.clone();
        for step in 0..=j {
            for i in 0..n {
                u[i] = (u[i] + x[step * n + i]).clamp(self.lower[i], self.upper[i]);
            }
        }
        u
    }
}

/// κ_s Σ_{running i} (u_i − ū_set)² of one parallel set for commands `u` (a pump runs where
/// u_i > 0), added term by term to `total`; its gradient added to `grad`.
fn add_set_speed_penalty(set: &[usize], u: &[f64], mut grad: Option<&mut [f64]>, total: &mut f64) {
    let running = || set.iter().copied().filter(|&i| u[i] > 0.0);
    let count = running().count();
    if count < 2 {
        return;
    }
    let mean = running().map(|i| u[i]).sum::<f64>() / count as f64;
    for i in running() {
        let deviation = u[i] - mean;
        *total += SET_SPEED_PENALTY * deviation * deviation;
        if let Some(g) = grad.as_deref_mut() {
            g[i] += 2.0 * SET_SPEED_PENALTY * deviation;
        }
    }
}

/// How far the command `u` of an agent breaks the plan's limits after `previous`: (its move,
/// its distance outside `range`). A pump switched on or off (either command 0) makes no move —
/// the rate limit restricts a running pump and a valve — and a stopped pump is in range.
pub fn command_violation(kind: AgentKind, range: (f64, f64), previous: f64, u: f64) -> (f64, f64) {
    let pump = kind == AgentKind::Pump;
    let moved = if pump && (u == 0.0 || previous == 0.0) { 0.0 } else { (u - previous).abs() };
    let outside = if pump && u == 0.0 { 0.0 } else { (range.0 - u).max(u - range.1).max(0.0) };
    (moved, outside)
}

/// The pump sets of `agents`, upstream first (by the depth of the pump's suction node from a
/// reservoir, then by agent order): pumps between the same two nodes, of equal curves and
/// equal cost parameters, make one set (a parallel set; a pump of its own is a set of one).
/// Their members are interchangeable: the optimal benchmark searches how many of a set run, and
/// (D)MPC runs a set's first members and ties the speeds of those running ([`PlanObjective`]).
pub fn pump_sets(network: &Network, agents: &Agents) -> Vec<Vec<usize>> {
    let (_, depth) = agents::topology::shortest_path_tree(network);
    let mut sets: Vec<Vec<usize>> = Vec::new();
    for p in agents.pumps() {
        let (a, link) = (&agents.list[p], &network.links[agents.list[p].link]);
        let twin = |q: usize| {
            let (b, other) = (&agents.list[q], &network.links[agents.list[q].link]);
            (other.from, other.to) == (link.from, link.to)
                && other.kind == link.kind
                && (b.weight, b.power_min, b.power_max) == (a.weight, a.power_min, a.power_max)
        };
        match sets.iter_mut().find(|set| twin(set[0])) {
            Some(set) => set.push(p),
            None => sets.push(vec![p]),
        }
    }
    sets.sort_by_key(|set| depth[network.links[agents.list[set[0]].link].from]);
    sets
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The gradient `g` of `v` at `x` equals central differences of step 1e-7 in every entry,
    /// to 1e-4 relative.
    fn assert_gradient_matches_central_differences(v: &mut PlanObjective, x: &[f64], g: &[f64]) {
        for k in 0..x.len() {
            let (mut up, mut down) = (x.to_vec(), x.to_vec());
            up[k] += 1e-7;
            down[k] -= 1e-7;
            let fd = (v.value(&up, None) - v.value(&down, None)) / 2e-7;
            assert!((fd - g[k]).abs() < 1e-4 * (1.0 + fd.abs()), "Δu {k}: {fd} vs {}", g[k]);
        }
    }
    #[test]
    fn switching_a_pump_is_no_move_and_a_stopped_pump_is_in_range() {
        let pump = (0.4, 1.0);
        assert_eq!(command_violation(AgentKind::Pump, pump, 0.0, 0.4), (0.0, 0.0));
        assert_eq!(command_violation(AgentKind::Pump, pump, 0.7, 0.0), (0.0, 0.0));
        let (moved, outside) = command_violation(AgentKind::Pump, pump, 0.5, 0.3);
        assert!((moved - 0.2).abs() < 1e-12 && (outside - 0.1).abs() < 1e-12);
        let (moved, outside) = command_violation(AgentKind::Valve, (0.0, 1.0), 0.0, 1.25);
        assert!((moved - 1.25).abs() < 1e-12 && (outside - 0.25).abs() < 1e-12);
    }

    #[test]
    fn plan_gradient_matches_finite_differences() {
        let (net, agents) = agents::booster_station();
        let surrogate = Surrogate::shipped(&net.name).unwrap().expect("shipped surrogate");
        let mut v = PlanObjective::new(surrogate, &net, &agents, 3);
        v.start = vec![0.8, 0.6, 0.5, 0.4, 0.3, 0.6, 0.95];
        v.lower = vec![0.4, 0.4, 0.0, 0.0, 0.0, 0.0, 0.0];
        v.demands = vec![0.0, 0.0, 0.3, 0.2, 0.4, 0.1, 0.3];
        v.bias = vec![1.0, -2.0, 0.01, 0.0, -0.02, 0.0, 0.01];
        // Some steps leave the range (valve 5 above 1, pump 2 below n_min): the penalty acts.
        let x: Vec<f64> = (0..21).map(|k| 0.1 * ((k as f64 * 0.7).sin())).collect();
        let mut g = vec![0.0; 21];
        let f0 = v.value(&x, Some(&mut g));
        assert!(f0.is_finite());
        assert_gradient_matches_central_differences(&mut v, &x, &g);
        let u2 = v.commands(&x, 2);
        assert!(u2.iter().zip(&v.lower).zip(&v.upper).all(|((u, lo), hi)| (lo..=hi).contains(&u)));
    }

    #[test]
    fn a_parallel_set_starts_one_member_more_only_where_the_running_ones_are_near_n_max() {
        let (net, agents, surrogate) = crate::testing::parallel_pair();
        let v = PlanObjective::new(surrogate, &net, &agents, 2);
        let (both, first, none) = ([true, true, true, true], [true, false, true, true], [false, false, true, true]);
        // From rest: one member may start, not two at once.
        let rest = [0.0, 0.0, 0.0, 0.0];
        assert!(v.keeps_staging(&first, &rest, 0.1) && !v.keeps_staging(&both, &rest, 0.1));
        // The first running: the second only once the first is within δ of n_max (1.0).
        assert!(!v.keeps_staging(&both, &[0.85, 0.0, 0.3, 0.3], 0.1));
        assert!(v.keeps_staging(&both, &[0.95, 0.0, 0.3, 0.3], 0.1));
        // Stopping is always allowed.
        assert!(v.keeps_staging(&none, &[0.5, 0.5, 0.3, 0.3], 0.1));
    }

    #[test]
    fn a_stopped_pump_has_no_range_penalty_outside_its_box() {
        // Generated parallel pair (not the booster station): the second twin stopped.
        let (net, agents, surrogate) = crate::testing::parallel_pair();
        let mut v = PlanObjective::new(surrogate, &net, &agents, 2);
        let (mut lower, mut upper) = (vec![0.0; 8], vec![0.0; 8]);
        v.set_pattern(&[true, false, true, true], &[0.9, 0.0, 0.3, 0.3], 0.1, &mut lower, &mut upper);
        assert_eq!((lower[1], upper[1], lower[5], upper[5]), (0.0, 0.0, 0.0, 0.0), "its box is [0, 0]");
        v.demands = vec![0.0, 0.0, 0.3, 0.2];
        let x = vec![0.05, 0.0, 0.1, -0.02, -0.03, 0.0, 0.0, 0.04];
        // A probe off the box in the stopped pump's entries (as PANOC's Lipschitz estimate makes)
        // sees the same V and the same gradient in the other entries.
        let mut probed = x.clone();
        (probed[1], probed[5]) = (1e-3, 2e-3);
        let (mut g, mut g_probed) = (vec![0.0; 8], vec![0.0; 8]);
        let (at, off) = (v.value(&x, Some(&mut g)), v.value(&probed, Some(&mut g_probed)));
        assert_eq!(at, off);
        assert_eq!(g, g_probed);
        // A running pump or a valve outside its range is still penalised: κ (u − hi)².
        let mut beyond = x.clone();
        beyond[2] = 0.8; // valve 2 from 0.3 to 1.1 at step 0, 1.08 at step 1
        let penalty = RANGE_PENALTY * (0.1f64.powi(2) + 0.08f64.powi(2));
        assert!(v.value(&beyond, None) > v.value(&x, None) + 0.5 * penalty);
    }

    #[test]
    fn the_running_members_of_a_parallel_set_are_drawn_to_their_mean_speed() {
        let (net, agents, surrogate) = crate::testing::parallel_pair();
        assert_eq!(pump_sets(&net, &agents), vec![vec![0, 1]]);
        let mut v = PlanObjective::new(surrogate, &net, &agents, 2);
        v.start = vec![0.8, 0.5, 0.4, 0.6];
        v.lower = vec![0.4, 0.4, 0.0, 0.0];
        v.demands = vec![0.0, 0.0, 0.3, 0.2];
        let x = vec![0.05, -0.02, 0.1, 0.0, -0.03, 0.04, 0.0, 0.1];
        // The penalty of step j: κ_s Σ (u_i − ū)², the members at 0.85, 0.48 then 0.82, 0.52.
        let spread = |a: f64, b: f64| 2.0 * ((a - b) / 2.0).powi(2);
        let expected = SET_SPEED_PENALTY * (spread(0.85, 0.48) + spread(0.82, 0.52));
        let mut unpenalised = PlanObjective::new(v.surrogate.clone(), &net, &agents, 2);
        unpenalised.sets.clear();
        (unpenalised.start, unpenalised.lower, unpenalised.demands) =
            (v.start.clone(), v.lower.clone(), v.demands.clone());
        let difference = v.value(&x, None) - unpenalised.value(&x, None);
        assert!((difference - expected).abs() < 1e-12, "{difference} vs {expected}");
        // A stopped member is no part of it.
        v.upper[1] = 0.0;
        v.lower[1] = 0.0;
        unpenalised.upper[1] = 0.0;
        unpenalised.lower[1] = 0.0;
        assert!((v.value(&x, None) - unpenalised.value(&x, None)).abs() < 1e-12);
        v.upper[1] = 1.0;
        v.lower[1] = 0.4;
        let mut g = vec![0.0; 8];
        v.value(&x, Some(&mut g));
        assert_gradient_matches_central_differences(&mut v, &x, &g);
    }
}
