//! V as a function of one agent's own increments, every other agent's held: a DMPC agent's
//! local search ([`crate::dmpc`]) moves only its own plan Δu_i(0 … L−1), so each evaluation of
//! V need not redo what the others' plans fix.
//!
//! At step j of the horizon the commands are u(j) = u⁰(j) + (u_i(j) − u⁰_i(j)) e_i, u⁰(j) the
//! held plan's. [`PlanObjective::hold_others`] computes once per local search, per step:
//! - what the surrogate's first layer sums of the other inputs ([`learning::Surrogate::hold`]),
//!   so that a prediction costs at most 4 + n/4 operations per first-layer unit instead of n,
//!   and the gradient's first layer one column;
//! - the others' range penalties κ dist(u_k(j), [lo_k, hi_k])² (k ≠ i), which u_i does not move.
//!
//! [`PlanObjective::value_along`] then adds, per step, every agent's stage cost c_k(ŷ_k + d_k)
//! (u_i moves every output of the surrogate), the set-speed penalties and the range penalties —
//! V of [`PlanObjective::value`] at that plan to the bit, the same sums in the same order, and
//! its gradient w.r.t. Δu_i(0 … L−1). The surrogate's middle and last layers are still
//! evaluated in full: their cost still grows with the plant (docs/scale.md).

use learning::SurrogateWorkspace;

use super::PlanObjective;

/// The others' plans as [`PlanObjective::hold_others`] held them.
pub struct HeldOthers {
    /// The agent whose increments move.
    agent: usize,
    /// Per step of the horizon: the commands u(j), agent i's the last evaluated.
    commands: Vec<Vec<f64>>,
    /// Per step: every agent's range penalty κ dist(u_k(j), [lo_k, hi_k])², agent i's the last
    /// evaluated (added in agent order, as [`PlanObjective::value`] adds them).
    penalties: Vec<Vec<f64>>,
    /// Per step: the surrogate held at u⁰(j) but input i ([`learning::Surrogate::hold`]).
    stages: Vec<SurrogateWorkspace>,
    /// ∂V/∂u_i(j), per step.
    slopes: Vec<f64>,
    /// The set-speed penalty's gradient w.r.t. every command (scratch; entry i is read).
    du: Vec<f64>,
}

impl PlanObjective {
    /// Hold every agent's increments but agent i's at those of `x` (step-major, L × n), for
    /// [`PlanObjective::value_along`], under the pattern, start commands and demands set now;
    /// after any change to those, hold again.
    pub fn hold_others(&mut self, i: usize, x: &[f64]) {
        let n = self.kinds.len();
        let mut held = self.held.take().unwrap_or_else(|| HeldOthers {
            agent: i,
            commands: vec![vec![0.0; n]; self.horizon],
            penalties: vec![vec![0.0; n]; self.horizon],
            stages: (0..self.horizon).map(|_| self.surrogate.workspace()).collect(),
            slopes: vec![0.0; self.horizon],
            du: vec![0.0; n],
        });
        held.agent = i;
        self.cumulative.copy_from_slice(&self.start);
        for j in 0..self.horizon {
            let (u, penalties) = (&mut held.commands[j], &mut held.penalties[j]);
            for k in 0..n {
                self.cumulative[k] += x[j * n + k];
                u[k] = self.cumulative[k].clamp(self.lower[k], self.upper[k]);
                penalties[k] = self.range_penalty(k, self.cumulative[k], u[k]).0;
            }
            self.surrogate.hold(u, i, &mut held.stages[j]);
        }
        self.held = Some(held);
    }

    /// V at the held plan ([`PlanObjective::hold_others`]) with agent i's increments `own`
    /// (Δu_i(0 … L−1)): [`PlanObjective::value`] at that plan, to the bit (the same operations
    /// in the same order); with `grad`, ∂V/∂Δu_i(k) = Σ_{j ≥ k} ∂V/∂u_i(j), the entries of
    /// `value`'s gradient for agent i. NaN where nothing is held.
    pub fn value_along(&mut self, own: &[f64], grad: Option<&mut [f64]>) -> f64 {
        let Some(mut held) = self.held.take() else { return f64::NAN };
        self.evaluations += 1;
        let i = held.agent;
        let mut dy = std::mem::take(&mut self.dy);
        let mut total = 0.0;
        let mut cumulative = self.start[i];
        for (j, &step) in own.iter().enumerate().take(self.horizon) {
            cumulative += step;
            let clamped = cumulative.clamp(self.lower[i], self.upper[i]);
            let u = &mut held.commands[j];
            u[i] = clamped;
            let y = self.surrogate.predict_along(i, clamped, &mut held.stages[j]);
            total += self.output_costs(u, y, &mut dy);
            if grad.is_some() {
                held.du[i] = self.surrogate.input_gradient_along(&mut held.stages[j], &dy, i);
            }
            total += self.set_speed_penalty(u, grad.is_some().then_some(&mut held.du[..]));
            let (penalty, outside) = self.range_penalty(i, cumulative, clamped);
            held.penalties[j][i] = penalty;
            // (Those of the agents not counted are 0: left out, an O(n) loop less.)
            for &k in &self.counted {
                total += held.penalties[j][k];
            }
            held.slopes[j] = if outside == 0.0 { held.du[i] } else { 2.0 * super::RANGE_PENALTY * outside };
        }
        if let Some(g) = grad {
            let mut acc = 0.0;
            for j in (0..self.horizon).rev() {
                acc += held.slopes[j];
                g[j] = acc;
            }
        }
        self.dy = dy;
        self.held = Some(held);
        total
    }
}

#[cfg(test)]
mod tests {
    use agents::{AgentKind, Agents};
    use hydraulics::Network;
    use learning::Surrogate;

    use crate::prediction::PlanObjective;

    /// For every agent i of `net`, under the pump pattern `on` (running pumps from 0.7, valves
    /// from 0.5) and a plan that leaves the range in places: V and ∂V/∂Δu_i of
    /// [`PlanObjective::value_along`] equal [`PlanObjective::value`]'s to the bit.
    fn assert_along_equals_full(net: &Network, agents: &Agents, surrogate: Surrogate, on: &[bool]) {
        let (n, horizon) = (agents.len(), 3);
        let mut v = PlanObjective::new(surrogate, net, agents, horizon);
        let command: Vec<f64> = (0..n).map(|k| if v.kind(k) == AgentKind::Pump { 0.7 } else { 0.5 }).collect();
        let (mut lower, mut upper) = (vec![0.0; n * horizon], vec![0.0; n * horizon]);
        v.set_pattern(on, &command, 0.1, &mut lower, &mut upper);
        for k in 0..n {
            v.demands[k] = if v.kind(k) == AgentKind::Valve { 0.2 + 0.05 * k as f64 } else { 0.0 };
            v.bias[k] = 0.01 * (k as f64 * 1.3).cos();
        }
        // Increments up to ±0.4: some cumulative commands leave their ranges (the penalty acts).
        let x: Vec<f64> = (0..n * horizon).map(|k| 0.4 * (k as f64 * 0.77).sin()).collect();
        let mut full_gradient = vec![0.0; n * horizon];
        let full = v.value(&x, Some(&mut full_gradient));
        for i in 0..n {
            v.hold_others(i, &x);
            let own: Vec<f64> = (0..horizon).map(|j| x[j * n + i]).collect();
            let mut g = vec![0.0; horizon];
            let along = v.value_along(&own, Some(&mut g));
            assert_eq!(along, full, "agent {i}: V along and in full");
            for j in 0..horizon {
                let expected = full_gradient[j * n + i];
                assert_eq!(g[j], expected, "agent {i}, step {j}: ∂V along and in full");
            }
            // Another own plan: equal to the full V with those increments in place.
            let moved: Vec<f64> = own.iter().map(|u| 0.5 * u - 0.03).collect();
            let mut y = x.clone();
            for (j, &m) in moved.iter().enumerate() {
                y[j * n + i] = m;
            }
            let (along, full) = (v.value_along(&moved, None), v.value(&y, None));
            assert_eq!(along, full, "agent {i}, moved: V along and in full");
        }
    }

    #[test]
    fn the_value_along_one_agents_increments_equals_the_full_value_on_a_generated_building() {
        // Two zones of three valves, pumps in series (8 agents), a surrogate of two hidden layers
        // trained in the test (seeded); the upper pump stopped, then both running.
        let net = hydraulics::generate::building(&hydraulics::generate::BuildingSpec::new(2, 3, 1)).unwrap();
        let agents = Agents::from_network(&net, &agents::CostWeights::default());
        let sampling = learning::Sampling { samples: 400, seed: 11, ..learning::Sampling::default() };
        let options = learning::TrainOptions { hidden: vec![16, 12], epochs: 3, seed: 11, ..Default::default() };
        let surrogate = Surrogate::fit(&net, &agents, &sampling, &options, &mut |_, _| {}).unwrap();
        let pumps: Vec<usize> = agents.pumps().collect();
        let mut on = vec![true; agents.len()];
        on[pumps[1]] = false;
        assert_along_equals_full(&net, &agents, surrogate.clone(), &on);
        assert_along_equals_full(&net, &agents, surrogate, &vec![true; agents.len()]);
        // A parallel pair (a set-speed penalty), both running.
        let (net, agents, surrogate) = crate::testing::parallel_pair();
        assert_along_equals_full(&net, &agents, surrogate, &[true; 4]);
    }

    #[test]
    fn the_value_along_one_agents_increments_equals_the_full_value_on_the_booster_stations_surrogate() {
        let (net, agents) = agents::booster_station();
        let surrogate = Surrogate::shipped(&net.name).unwrap().expect("shipped surrogate");
        let mut on = vec![true; agents.len()];
        assert_along_equals_full(&net, &agents, surrogate.clone(), &on);
        on[agents.pumps().nth(1).unwrap()] = false;
        assert_along_equals_full(&net, &agents, surrogate, &on);
    }
}
